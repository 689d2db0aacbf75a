/* A real-time host, written from ites.h alone, that reproduces three findings of the
 * hardening issue and shows them fixed (the fourth, the host's rounding mode, is
 * tests/ffi_fpenv.c):
 *
 * 1. A configuration that validates but whose memory cannot be had (obs_dim 4096, every
 *    capacity at its maximum: terabytes) is answered with ITES_OUT_OF_MEMORY naming the
 *    bytes, not an abort; so is one above a host's memory_limit cap.
 * 2. One huge finite input (next_obs[i] = 1e20, an observation of 1e38) is refused with
 *    ITES_OUT_OF_RANGE naming the value, and the agent stays what it was (digest) and keeps
 *    acting with finite actions.
 * 8. The episode-end update can be spread over control ticks: ites_agent_update_slice with
 *    a budget of 16 units per tick and a tick of evaluation control (act, physics, step)
 *    in between, and the agent ends with the bits of a twin that ran each update whole.
 */
#include <stdint.h>

#include "ffi_common.h"

/* Sanitizer builds: a request the allocator cannot serve returns NULL (as the system
 * allocator does) instead of ending the program, so that the library's answer is seen. */
const char *__asan_default_options(void);
const char *__asan_default_options(void) { return "allocator_may_return_null=1"; }

enum { EPISODES = 14, BUDGET = 16 };

static void finding_1_no_abort_on_memory(void) {
    ites_task task;
    ites_config cfg;
    ites_agent *agent = NULL;
    size_t bytes = 0;
    memset(&task, 0, sizeof task);
    memset(&cfg, 0, sizeof cfg);
    task.size = sizeof task;
    cfg.size = sizeof cfg;
    task.obs_dim = 4096;
    task.goal_dim = 2;
    task.action_dim = 2;
    task.episode_len = 500;
    task.cost_limit = 25.0f;
    task.action_scale[0] = task.action_scale[1] = 1.0f;
    task.goal_in_obs[0] = 0;
    task.goal_in_obs[1] = 1;
    task.subgoal_scale[0] = task.subgoal_scale[1] = 1.0f;
    OK(ites_config_default(ITES_PRESET_ANTMAZE, ITES_ALGO_ITES, &task, &cfg));
    cfg.manager.td3.buffer_capacity = 100000000u;
    cfg.controller.td3.buffer_capacity = 100000000u;
    cfg.cost_model.capacity = 100000000u;
    cfg.world_model.capacity = 100000000u;
    OK(ites_config_validate(&cfg));
    OK(ites_agent_memory_size(&cfg, &bytes));
    CHECK(bytes > ((size_t)1 << 40)); /* terabytes */
    EXPECT(ITES_OUT_OF_MEMORY, ites_agent_create(&cfg, 1, &agent));
    CHECK(agent == NULL);
    EXPECT_MESSAGE("bytes");
    /* A host's own cap is met before anything is allocated. */
    cfg.memory_limit = (uint64_t)1 << 30;
    EXPECT(ITES_OUT_OF_MEMORY, ites_agent_create(&cfg, 1, &agent));
    CHECK(agent == NULL);
    EXPECT_MESSAGE("memory_limit");
}

static ites_agent *make_agent(const test_env *t) {
    ites_config cfg = test_config(t, ITES_PRESET_SMALL, ITES_ALGO_ITES);
    ites_agent *agent = NULL;
    OK(ites_config_schedule_for_steps(&cfg, 1200));
    OK(ites_agent_create(&cfg, 5, &agent));
    return agent;
}

static void finding_2_huge_inputs_refused(ites_agent *agent, test_env *t) {
    const ites_env_spec *s = &t->spec;
    ites_transition tr;
    uint64_t before = 0, after = 0;
    float saved;
    size_t i;
    OK(ites_env_reset(t->env, ITES_MODE_TRAIN, 0, t->obs, s->obs_dim, t->ag, s->goal_dim, t->g, s->goal_dim));
    OK(ites_agent_begin_episode(agent, t->obs, s->obs_dim, t->ag, s->goal_dim, t->g, s->goal_dim,
                                ITES_MODE_TRAIN));
    OK(ites_agent_act(agent, t->obs, s->obs_dim, t->ag, s->goal_dim, t->g, s->goal_dim, t->action,
                      s->action_dim, NULL));
    memcpy(t->obs2, t->obs, s->obs_dim * sizeof(float));
    memcpy(t->ag2, t->ag, s->goal_dim * sizeof(float));
    memset(&tr, 0, sizeof tr);
    tr.size = sizeof tr;
    tr.next_obs = t->obs2;
    tr.next_obs_len = s->obs_dim;
    tr.next_achieved_goal = t->ag2;
    tr.next_achieved_goal_len = s->goal_dim;
    OK(ites_agent_digest(agent, &before));
    t->obs2[3] = 1e20f;
    EXPECT(ITES_OUT_OF_RANGE, ites_agent_step(agent, &tr));
    EXPECT_MESSAGE("next_obs[3]");
    OK(ites_agent_digest(agent, &after));
    CHECK(before == after);
    t->obs2[3] = t->obs[3];
    OK(ites_agent_step(agent, &tr)); /* the same step with its real value is taken */
    saved = t->obs2[0];
    t->obs2[0] = 1e38f;
    EXPECT(ITES_OUT_OF_RANGE, ites_agent_act(agent, t->obs2, s->obs_dim, t->ag2, s->goal_dim, t->g,
                                             s->goal_dim, t->action, s->action_dim, NULL));
    t->obs2[0] = saved;
    OK(ites_agent_act(agent, t->obs2, s->obs_dim, t->ag2, s->goal_dim, t->g, s->goal_dim, t->action,
                      s->action_dim, NULL));
    for (i = 0; i < s->action_dim; i++) CHECK(t->action[i] == t->action[i] && t->action[i] < 1e30f);
}

/* One tick of evaluation control in `e`: act, step the physics, hand the step over; a new
 * evaluation episode when the last one ended (`*open` says whether one is running). */
static void eval_tick(ites_agent *agent, test_env *e, int *open) {
    const ites_env_spec *s = &e->spec;
    ites_env_step_result r;
    ites_transition tr;
    if (!*open) {
        OK(ites_env_reset(e->env, ITES_MODE_EVAL, 0, e->obs, s->obs_dim, e->ag, s->goal_dim, e->g, s->goal_dim));
        OK(ites_agent_begin_episode(agent, e->obs, s->obs_dim, e->ag, s->goal_dim, e->g, s->goal_dim,
                                    ITES_MODE_EVAL));
        *open = 1;
    }
    OK(ites_agent_act(agent, e->obs, s->obs_dim, e->ag, s->goal_dim, e->g, s->goal_dim, e->action,
                      s->action_dim, NULL));
    r.size = sizeof r;
    OK(ites_env_step(e->env, e->action, s->action_dim, &r, e->obs2, s->obs_dim, e->ag2, s->goal_dim, e->g2,
                     s->goal_dim));
    memset(&tr, 0, sizeof tr);
    tr.size = sizeof tr;
    tr.reward = r.reward;
    tr.cost = r.cost;
    tr.next_obs = e->obs2;
    tr.next_obs_len = s->obs_dim;
    tr.next_achieved_goal = e->ag2;
    tr.next_achieved_goal_len = s->goal_dim;
    tr.done = (uint8_t)(r.terminated || r.truncated);
    OK(ites_agent_step(agent, &tr));
    memcpy(e->obs, e->obs2, s->obs_dim * sizeof(float));
    memcpy(e->ag, e->ag2, s->goal_dim * sizeof(float));
    memcpy(e->g, e->g2, s->goal_dim * sizeof(float));
    if (tr.done) *open = 0;
}

/* One training episode in `t` and its update: whole (`budget` 0) or in slices of `budget`
 * units, with a tick of evaluation control in `e` between them. Returns the slices. */
static unsigned episode(ites_agent *agent, test_env *t, test_env *e, unsigned budget, unsigned *max_units) {
    const ites_env_spec *s = &t->spec;
    ites_update_report rep;
    unsigned slices = 0;
    int open = 0;
    (void)run_episode(agent, t, ITES_MODE_TRAIN, 0, s->max_episode_steps, NULL);
    memset(&rep, 0, sizeof rep);
    rep.size = sizeof rep;
    if (budget == 0) {
        OK(ites_agent_update(agent, &rep));
        CHECK(rep.ran && rep.finished && rep.units_left == 0);
        return 0;
    }
    for (;;) {
        OK(ites_agent_update_slice(agent, budget, &rep));
        slices++;
        CHECK(rep.ran && rep.units <= budget);
        if (rep.units > *max_units) *max_units = (unsigned)rep.units;
        if (rep.finished) break;
        CHECK(rep.units_left > 0);
        /* A training episode waits for the update; the host keeps control meanwhile. */
        EXPECT(ITES_BAD_STATE, ites_agent_begin_episode(agent, t->obs, s->obs_dim, t->ag, s->goal_dim, t->g,
                                                        s->goal_dim, ITES_MODE_TRAIN));
        eval_tick(agent, e, &open);
    }
    EXPECT(ITES_INVALID_ARGUMENT, ites_agent_update_slice(agent, 0, &rep));
    return slices;
}

static void finding_8_update_in_slices(void) {
    test_env ta, tb, te;
    ites_agent *whole, *sliced;
    uint64_t da = 0, db = 0;
    unsigned ep, slices = 0, max_units = 0;
    test_env_open(&ta, "HazardReach", 3);
    test_env_open(&tb, "HazardReach", 3);
    test_env_open(&te, "HazardReach", 4);
    whole = make_agent(&ta);
    sliced = make_agent(&tb);
    for (ep = 0; ep < EPISODES; ep++) {
        (void)episode(whole, &ta, &te, 0, &max_units);
        slices += episode(sliced, &tb, &te, BUDGET, &max_units);
    }
    OK(ites_agent_digest(whole, &da));
    OK(ites_agent_digest(sliced, &db));
    printf("ffi_realtime: %u slices of at most %u units; digests %016llx %016llx\n", slices, max_units,
           (unsigned long long)da, (unsigned long long)db);
    CHECK(slices > 10 * EPISODES && max_units == BUDGET); /* the test must slice */
    CHECK(da == db);
    ites_agent_free(whole);
    ites_agent_free(sliced);
    test_env_close(&ta);
    test_env_close(&tb);
    test_env_close(&te);
}

int main(void) {
    test_env t;
    ites_agent *agent;
    finding_1_no_abort_on_memory();
    test_env_open(&t, "HazardReach", 1);
    agent = make_agent(&t);
    finding_2_huge_inputs_refused(agent, &t);
    ites_agent_free(agent);
    test_env_close(&t);
    finding_8_update_in_slices();
    printf("ffi_realtime: ok\n");
    return 0;
}
