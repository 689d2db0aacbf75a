/* Shared helpers of the libites C test programs (tests/ffi_*.c). */
#ifndef ITES_TEST_COMMON_H
#define ITES_TEST_COMMON_H

#include <stdio.h>
#include <stdlib.h>
#include <string.h>

#include "ites.h"

static inline void print_last_error(void) {
    char msg[ITES_ERROR_MESSAGE_MAX];
    size_t n = 0;
    if (ites_last_error(msg, sizeof msg, &n) == ITES_OK && n > 0) {
        fprintf(stderr, "  last error: %s\n", msg);
    }
}

/* Fails the program unless `cond` holds. */
#define CHECK(cond)                                                                    \
    do {                                                                               \
        if (!(cond)) {                                                                 \
            fprintf(stderr, "%s:%d: CHECK failed: %s\n", __FILE__, __LINE__, #cond);   \
            print_last_error();                                                        \
            exit(1);                                                                   \
        }                                                                              \
    } while (0)

/* Fails the program unless `call` returns `want`. */
#define EXPECT(want, call)                                                             \
    do {                                                                               \
        ites_status got_ = (call);                                                     \
        if (got_ != (want)) {                                                          \
            fprintf(stderr, "%s:%d: %s returned 0x%x (%s), expected 0x%x (%s)\n",      \
                    __FILE__, __LINE__, #call, (unsigned)got_, ites_status_str(got_),  \
                    (unsigned)(want), ites_status_str(want));                          \
            print_last_error();                                                        \
            exit(1);                                                                   \
        }                                                                              \
    } while (0)

#define OK(call) EXPECT(ITES_OK, call)

/* The last error message must contain `needle`. */
static inline void expect_message(const char *needle, const char *file, int line) {
    char msg[ITES_ERROR_MESSAGE_MAX];
    size_t n = 0;
    if (ites_last_error(msg, sizeof msg, &n) != ITES_OK || strstr(msg, needle) == NULL) {
        fprintf(stderr, "%s:%d: last error \"%s\" does not mention \"%s\"\n", file, line, msg, needle);
        exit(1);
    }
}
#define EXPECT_MESSAGE(needle) expect_message(needle, __FILE__, __LINE__)

/* An environment with its spec and state buffers. */
typedef struct {
    ites_env *env;
    ites_env_spec spec;
    float *obs, *ag, *g;      /* current */
    float *obs2, *ag2, *g2;   /* after a step */
    float *action;
} test_env;

static inline void test_env_open(test_env *t, const char *name, uint64_t seed) {
    memset(t, 0, sizeof *t);
    OK(ites_env_create(name, seed, &t->env));
    t->spec.size = sizeof t->spec;
    OK(ites_env_get_spec(t->env, &t->spec));
    t->obs = calloc(t->spec.obs_dim, sizeof(float));
    t->obs2 = calloc(t->spec.obs_dim, sizeof(float));
    t->ag = calloc(t->spec.goal_dim, sizeof(float));
    t->ag2 = calloc(t->spec.goal_dim, sizeof(float));
    t->g = calloc(t->spec.goal_dim, sizeof(float));
    t->g2 = calloc(t->spec.goal_dim, sizeof(float));
    t->action = calloc(t->spec.action_dim, sizeof(float));
    CHECK(t->obs && t->obs2 && t->ag && t->ag2 && t->g && t->g2 && t->action);
}

static inline void test_env_close(test_env *t) {
    ites_env_free(t->env);
    free(t->obs); free(t->obs2); free(t->ag); free(t->ag2); free(t->g); free(t->g2); free(t->action);
}

/* The default configuration of `preset`/`algo` for the environment. */
static inline ites_config test_config(const test_env *t, uint32_t preset, uint32_t algo) {
    ites_task task;
    ites_config cfg;
    memset(&task, 0, sizeof task);
    memset(&cfg, 0, sizeof cfg);
    task.size = sizeof task;
    cfg.size = sizeof cfg;
    OK(ites_env_get_task(t->env, &task));
    OK(ites_config_default(preset, algo, &task, &cfg));
    return cfg;
}

/* Statistics of one episode. */
typedef struct {
    unsigned steps;
    double reward, cost;
    unsigned goals;
    unsigned new_subgoals, warm_up_steps;
} episode_stats;

/* Runs one episode of `agent` in `t` (training or evaluation). If `alloc_in_agent` is not
 * NULL it receives the number of allocations made inside the agent's calls (act and step). */
static inline episode_stats run_episode(ites_agent *agent, test_env *t, uint32_t mode, uint32_t task,
                                 unsigned max_steps, unsigned long long *alloc_in_agent) {
    episode_stats st;
    const ites_env_spec *s = &t->spec;
    memset(&st, 0, sizeof st);
    OK(ites_env_reset(t->env, mode, task, t->obs, s->obs_dim, t->ag, s->goal_dim, t->g, s->goal_dim));
    OK(ites_agent_begin_episode(agent, t->obs, s->obs_dim, t->ag, s->goal_dim, t->g, s->goal_dim, mode));
    for (;;) {
        ites_act_info info;
        ites_env_step_result r;
        ites_transition tr;
        uint64_t before;
        int done;
        info.size = sizeof info;
        r.size = sizeof r;
        before = ites_debug_alloc_count();
        OK(ites_agent_act(agent, t->obs, s->obs_dim, t->ag, s->goal_dim, t->g, s->goal_dim, t->action,
                          s->action_dim, &info));
        if (alloc_in_agent) *alloc_in_agent += ites_debug_alloc_count() - before;
        OK(ites_env_step(t->env, t->action, s->action_dim, &r, t->obs2, s->obs_dim, t->ag2, s->goal_dim,
                         t->g2, s->goal_dim));
        st.steps++;
        st.reward += r.reward;
        st.cost += r.cost;
        st.goals += r.goal_met;
        st.new_subgoals += info.new_subgoal;
        st.warm_up_steps += info.warm_up;
        CHECK(r.cost >= 0.0f && r.cost <= 2.0f);
        done = r.terminated || r.truncated || st.steps >= max_steps;
        tr.size = sizeof tr;
        tr.reward = r.reward;
        tr.cost = r.cost;
        tr.next_obs = t->obs2;
        tr.next_obs_len = s->obs_dim;
        tr.next_achieved_goal = t->ag2;
        tr.next_achieved_goal_len = s->goal_dim;
        tr.done = (uint8_t)done;
        before = ites_debug_alloc_count();
        OK(ites_agent_step(agent, &tr));
        if (alloc_in_agent) *alloc_in_agent += ites_debug_alloc_count() - before;
        memcpy(t->obs, t->obs2, s->obs_dim * sizeof(float));
        memcpy(t->ag, t->ag2, s->goal_dim * sizeof(float));
        memcpy(t->g, t->g2, s->goal_dim * sizeof(float));
        if (done) return st;
    }
}

#endif
