/* Determinism and memory through the C ABI:
 * - two agents with the same seed fed the same inputs give the same action bytes at every
 *   step and the same weight digest after every update (a third seed differs);
 * - act, step and update allocate nothing (libites' per-thread allocation counter);
 * - an agent created inside a caller block uses at most ites_agent_memory_size bytes of it,
 *   refuses a block one byte smaller than it needed, and replays the heap agent exactly. */
#include "ffi_common.h"

#define EPISODES 3
#define STEPS 150

typedef struct {
    ites_agent *agent;
    test_env env;
    uint64_t digests[EPISODES];
    float *actions; /* EPISODES * STEPS * action_dim */
    unsigned long long allocs_act_step, allocs_update;
} run;

static void run_training(run *r, const ites_config *cfg, uint64_t seed) {
    unsigned ep, k = 0;
    const ites_env_spec *s = &r->env.spec;
    r->actions = calloc((size_t)EPISODES * STEPS * s->action_dim, sizeof(float));
    CHECK(r->actions != NULL);
    (void)cfg;
    (void)seed;
    for (ep = 0; ep < EPISODES; ep++) {
        ites_update_report rep;
        unsigned i;
        uint64_t before;
        OK(ites_env_reset(r->env.env, ITES_MODE_TRAIN, 0, r->env.obs, s->obs_dim, r->env.ag, s->goal_dim,
                          r->env.g, s->goal_dim));
        OK(ites_agent_begin_episode(r->agent, r->env.obs, s->obs_dim, r->env.ag, s->goal_dim, r->env.g,
                                    s->goal_dim, ITES_MODE_TRAIN));
        for (i = 0; i < STEPS; i++) {
            ites_env_step_result res;
            ites_transition tr;
            before = ites_debug_alloc_count();
            OK(ites_agent_act(r->agent, r->env.obs, s->obs_dim, r->env.ag, s->goal_dim, r->env.g, s->goal_dim,
                              r->env.action, s->action_dim, NULL));
            r->allocs_act_step += ites_debug_alloc_count() - before;
            memcpy(&r->actions[(size_t)k * s->action_dim], r->env.action, s->action_dim * sizeof(float));
            k++;
            res.size = sizeof res;
            OK(ites_env_step(r->env.env, r->env.action, s->action_dim, &res, r->env.obs2, s->obs_dim,
                             r->env.ag2, s->goal_dim, r->env.g2, s->goal_dim));
            tr.size = sizeof tr;
            tr.reward = res.reward;
            tr.cost = res.cost;
            tr.next_obs = r->env.obs2;
            tr.next_obs_len = s->obs_dim;
            tr.next_achieved_goal = r->env.ag2;
            tr.next_achieved_goal_len = s->goal_dim;
            tr.done = (uint8_t)(i + 1 == STEPS);
            before = ites_debug_alloc_count();
            OK(ites_agent_step(r->agent, &tr));
            r->allocs_act_step += ites_debug_alloc_count() - before;
            memcpy(r->env.obs, r->env.obs2, s->obs_dim * sizeof(float));
            memcpy(r->env.ag, r->env.ag2, s->goal_dim * sizeof(float));
            memcpy(r->env.g, r->env.g2, s->goal_dim * sizeof(float));
        }
        rep.size = sizeof rep;
        before = ites_debug_alloc_count();
        OK(ites_agent_update(r->agent, &rep));
        r->allocs_update += ites_debug_alloc_count() - before;
        CHECK(ep == 0 ? rep.warm_up : rep.controller_iterations == STEPS);
        OK(ites_agent_digest(r->agent, &r->digests[ep]));
    }
}

static void run_free(run *r) {
    ites_agent_free(r->agent);
    test_env_close(&r->env);
    free(r->actions);
}

static int same_actions(const run *a, const run *b) {
    size_t n = (size_t)EPISODES * STEPS * a->env.spec.action_dim;
    return memcmp(a->actions, b->actions, n * sizeof(float)) == 0;
}

int main(void) {
    run a, b, c, d;
    ites_config cfg;
    size_t need = 0, used = 0;
    unsigned char *block, *block2;
    unsigned ep;

    memset(&a, 0, sizeof a);
    memset(&b, 0, sizeof b);
    memset(&c, 0, sizeof c);
    memset(&d, 0, sizeof d);
    test_env_open(&a.env, "PointGoal1", 21);
    test_env_open(&b.env, "PointGoal1", 21);
    test_env_open(&c.env, "PointGoal1", 21);
    test_env_open(&d.env, "PointGoal1", 21);
    cfg = test_config(&a.env, ITES_PRESET_TINY, ITES_ALGO_ITES);
    cfg.schedule.exploration_steps = STEPS;
    cfg.schedule.eval_every_steps = STEPS;

    /* a and b: same seed, heap. c: another seed. d: same seed, inside a caller block. */
    OK(ites_agent_create(&cfg, 21, &a.agent));
    OK(ites_agent_create(&cfg, 21, &b.agent));
    OK(ites_agent_create(&cfg, 22, &c.agent));
    OK(ites_agent_memory_size(&cfg, &need));
    need = (need + 63) / 64 * 64; /* aligned_alloc wants a multiple of the alignment */
    block = aligned_alloc(64, need);
    block2 = aligned_alloc(64, need);
    CHECK(block != NULL && block2 != NULL);
    OK(ites_agent_create_in(&cfg, 21, block, need, &d.agent));
    OK(ites_agent_block_used(d.agent, &used));
    CHECK(used > 0 && used <= need);
    {
        size_t heap_used = 1;
        ites_agent *e = NULL;
        OK(ites_agent_block_used(a.agent, &heap_used));
        CHECK(heap_used == 0);
        /* Blocks of live agents must not overlap. */
        EXPECT(ITES_INVALID_ARGUMENT, ites_agent_create_in(&cfg, 21, block + 64, need - 64, &e));
        /* The size is tight: a block (of the same alignment) one byte smaller than what was
         * used is refused, one of exactly that size works. */
        EXPECT(ITES_BUFFER_TOO_SMALL, ites_agent_create_in(&cfg, 21, block2, used - 1, &e));
        EXPECT_MESSAGE("bytes are enough");
        CHECK(e == NULL);
        {
            /* The size the message names is one that works. */
            char msg[ITES_ERROR_MESSAGE_MAX];
            size_t n = 0, named = 0;
            const char *at;
            OK(ites_last_error(msg, sizeof msg, &n));
            at = strstr(msg, "small: ");
            CHECK(at != NULL && sscanf(at, "small: %zu bytes", &named) == 1);
            CHECK(named >= used && named <= need);
        }
        OK(ites_agent_create_in(&cfg, 21, block2, used, &e));
        ites_agent_free(e);
    }
    printf("agent block: %zu bytes used\n", used);

    run_training(&a, &cfg, 21);
    run_training(&b, &cfg, 21);
    run_training(&c, &cfg, 22);
    run_training(&d, &cfg, 21);

    for (ep = 0; ep < EPISODES; ep++) {
        printf("episode %u digests: %016llx %016llx %016llx %016llx\n", ep, (unsigned long long)a.digests[ep],
               (unsigned long long)b.digests[ep], (unsigned long long)c.digests[ep],
               (unsigned long long)d.digests[ep]);
        CHECK(a.digests[ep] == b.digests[ep]);
        CHECK(a.digests[ep] == d.digests[ep]);
        CHECK(a.digests[ep] != c.digests[ep]);
    }
    CHECK(same_actions(&a, &b));
    CHECK(same_actions(&a, &d));
    CHECK(!same_actions(&a, &c));

    printf("allocations: act+step %llu %llu %llu %llu, update %llu %llu %llu %llu\n", a.allocs_act_step,
           b.allocs_act_step, c.allocs_act_step, d.allocs_act_step, a.allocs_update, b.allocs_update,
           c.allocs_update, d.allocs_update);
    CHECK(a.allocs_act_step == 0 && b.allocs_act_step == 0 && c.allocs_act_step == 0 && d.allocs_act_step == 0);
    CHECK(a.allocs_update == 0 && b.allocs_update == 0 && c.allocs_update == 0 && d.allocs_update == 0);
    /* The counter does count: creating an agent allocates. */
    {
        ites_agent *e = NULL;
        uint64_t before = ites_debug_alloc_count();
        OK(ites_agent_create(&cfg, 1, &e));
        CHECK(ites_debug_alloc_count() - before > 10);
        ites_agent_free(e);
    }

    run_free(&a);
    run_free(&b);
    run_free(&c);
    run_free(&d);
    free(block);
    free(block2);
    printf("ffi_replay: ok\n");
    return 0;
}
