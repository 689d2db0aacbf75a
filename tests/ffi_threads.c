/* Threads through the C ABI, written from ites.h alone: an agent whose training update
 * computes on 2 threads (config.threads), and one switched from 1 to 3 threads mid-run
 * (ites_agent_set_threads), end every update with the bits of a one-thread twin; act, step and
 * update allocate nothing on any thread (the workers included: ites_debug_alloc_count_all);
 * bad counts and a threaded agent in a caller block are refused with the documented
 * statuses. */
#include <stdint.h>

#include "ffi_common.h"

enum { EPISODES = 12, MAX_STEPS = 200 };

/* One training episode and its update; adds the allocation calls made (on any thread)
 * inside the agent's act, step and update to *allocs. */
static void train_episode(ites_agent *agent, test_env *t, unsigned long long *allocs) {
    const ites_env_spec *s = &t->spec;
    unsigned steps = 0;
    uint64_t before;
    ites_update_report rep;
    OK(ites_env_reset(t->env, ITES_MODE_TRAIN, 0, t->obs, s->obs_dim, t->ag, s->goal_dim, t->g, s->goal_dim));
    OK(ites_agent_begin_episode(agent, t->obs, s->obs_dim, t->ag, s->goal_dim, t->g, s->goal_dim,
                                ITES_MODE_TRAIN));
    for (;;) {
        ites_env_step_result r;
        ites_transition tr;
        int done;
        r.size = sizeof r;
        before = ites_debug_alloc_count_all();
        OK(ites_agent_act(agent, t->obs, s->obs_dim, t->ag, s->goal_dim, t->g, s->goal_dim, t->action,
                          s->action_dim, NULL));
        *allocs += ites_debug_alloc_count_all() - before;
        OK(ites_env_step(t->env, t->action, s->action_dim, &r, t->obs2, s->obs_dim, t->ag2, s->goal_dim,
                         t->g2, s->goal_dim));
        steps++;
        done = r.terminated || r.truncated || steps >= MAX_STEPS;
        tr.size = sizeof tr;
        tr.reward = r.reward;
        tr.cost = r.cost;
        tr.next_obs = t->obs2;
        tr.next_obs_len = s->obs_dim;
        tr.next_achieved_goal = t->ag2;
        tr.next_achieved_goal_len = s->goal_dim;
        tr.done = (uint8_t)done;
        before = ites_debug_alloc_count_all();
        OK(ites_agent_step(agent, &tr));
        *allocs += ites_debug_alloc_count_all() - before;
        memcpy(t->obs, t->obs2, s->obs_dim * sizeof(float));
        memcpy(t->ag, t->ag2, s->goal_dim * sizeof(float));
        memcpy(t->g, t->g2, s->goal_dim * sizeof(float));
        if (done) break;
    }
    rep.size = sizeof rep;
    before = ites_debug_alloc_count_all();
    OK(ites_agent_update(agent, &rep));
    *allocs += ites_debug_alloc_count_all() - before;
    CHECK(rep.ran);
}

int main(void) {
    test_env t1, t2, t3;
    ites_config cfg;
    ites_agent *one = NULL, *two = NULL, *switched = NULL, *bad = NULL;
    unsigned long long allocs_one = 0, allocs_two = 0, allocs_switched = 0;
    uint64_t d1 = 0, d2 = 0, d3 = 0;
    size_t bytes = 0;
    void *block;
    int ep;
    test_env_open(&t1, "HazardReach", 41);
    test_env_open(&t2, "HazardReach", 41);
    test_env_open(&t3, "HazardReach", 41);
    cfg = test_config(&t1, ITES_PRESET_SMALL, ITES_ALGO_ITES);
    OK(ites_config_schedule_for_steps(&cfg, 1500));
    CHECK(cfg.threads == 1); /* the default: the host decides */
    OK(ites_agent_create(&cfg, 5, &one));
    OK(ites_agent_create(&cfg, 5, &switched));
    cfg.threads = 2;
    OK(ites_agent_create(&cfg, 5, &two));

    /* Bad counts: refused, nothing changes. */
    EXPECT(ITES_INVALID_CONFIG, ites_agent_set_threads(switched, 0));
    EXPECT_MESSAGE("threads");
    EXPECT(ITES_INVALID_CONFIG, ites_agent_set_threads(switched, 65));
    cfg.threads = 0;
    EXPECT(ITES_INVALID_CONFIG, ites_config_validate(&cfg));
    EXPECT_MESSAGE("threads");
    /* An agent in a caller block computes on the calling thread only. */
    cfg.threads = 2;
    OK(ites_agent_memory_size(&cfg, &bytes));
    block = malloc(bytes);
    CHECK(block != NULL);
    EXPECT(ITES_INVALID_ARGUMENT, ites_agent_create_in(&cfg, 5, block, bytes, &bad));
    EXPECT_MESSAGE("threads");
    CHECK(bad == NULL);
    free(block);

    for (ep = 0; ep < EPISODES; ep++) {
        if (ep == 4) OK(ites_agent_set_threads(switched, 3));
        train_episode(one, &t1, &allocs_one);
        train_episode(two, &t2, &allocs_two);
        train_episode(switched, &t3, &allocs_switched);
        OK(ites_agent_digest(one, &d1));
        OK(ites_agent_digest(two, &d2));
        OK(ites_agent_digest(switched, &d3));
        if (d1 != d2 || d1 != d3) {
            fprintf(stderr, "episode %d: digests %016llx (1 thread), %016llx (2), %016llx (1 then 3)\n", ep,
                    (unsigned long long)d1, (unsigned long long)d2, (unsigned long long)d3);
            return 1;
        }
    }
    if (allocs_one || allocs_two || allocs_switched) {
        fprintf(stderr, "allocations in act/step/update: %llu (1 thread), %llu (2), %llu (1 then 3)\n",
                allocs_one, allocs_two, allocs_switched);
        return 1;
    }
    ites_agent_free(one);
    ites_agent_free(two);
    ites_agent_free(switched);
    test_env_close(&t1);
    test_env_close(&t2);
    test_env_close(&t3);
    printf("ffi_threads: ok digest %016llx\n", (unsigned long long)d1);
    return 0;
}
