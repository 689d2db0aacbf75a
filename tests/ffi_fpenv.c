/* A host that keeps its own floating-point state: it trains ITES (tiny preset) on a small
 * integer-valued walk once in each of the four rounding modes (fesetround) and once more with
 * every floating-point exception unmasked where the platform allows it, and checks that the
 * agent's actions, byte for byte, and its digest are the same every time, and that the
 * host's mode is what it set after every call.
 *
 * The host's physics is integer arithmetic (positions in 1/1024 units) so that its own
 * results do not depend on the rounding mode: only the agent's could. */
#define _GNU_SOURCE
#include <fenv.h>
#include <stdint.h>

#include "ffi_common.h"

enum { EPISODES = 12, STEPS = 20, OBS = 2 };

/* FNV-1a over bytes. */
static uint64_t fnv(uint64_t h, const void *p, size_t n) {
    const unsigned char *b = (const unsigned char *)p;
    size_t i;
    for (i = 0; i < n; i++) {
        h ^= b[i];
        h *= 0x100000001B3ULL;
    }
    return h;
}

typedef struct {
    uint64_t actions;
    uint64_t digest;
} outcome;

static void check_mode(int mode) {
    CHECK(fegetround() == mode);
}

static outcome train(int mode) {
    ites_task task;
    ites_config cfg;
    ites_agent *agent = NULL;
    outcome out = {0xCBF29CE484222325ULL, 0};
    int ep, t;
    memset(&task, 0, sizeof task);
    task.size = sizeof task;
    task.obs_dim = OBS;
    task.goal_dim = 1;
    task.action_dim = 1;
    task.episode_len = STEPS;
    task.cost_limit = 2.0f;
    task.controller_sees_xy = 1;
    task.action_scale[0] = 1.0f;
    task.goal_in_obs[0] = 0;
    task.subgoal_scale[0] = 0.5f;
    cfg.size = sizeof cfg;
    OK(ites_config_default(ITES_PRESET_TINY, ITES_ALGO_ITES, &task, &cfg));
    cfg.schedule.exploration_steps = 60;
    cfg.schedule.eval_every_steps = 100;
    OK(ites_agent_create(&cfg, 7, &agent));
    check_mode(mode);
    for (ep = 0; ep < EPISODES; ep++) {
        /* Position x and velocity v in 1/1024 units; the goal at x = 1. */
        int32_t x = -100 + 17 * ep, v = 0;
        float s[OBS], g[1] = {1.0f}, a[1];
        ites_update_report rep;
        s[0] = (float)x / 1024.0f;
        s[1] = (float)v / 1024.0f;
        OK(ites_agent_begin_episode(agent, s, OBS, s, 1, g, 1, ITES_MODE_TRAIN));
        for (t = 0; t < STEPS; t++) {
            ites_transition tr;
            int32_t x0 = x, da;
            float s2[OBS];
            OK(ites_agent_act(agent, s, OBS, s, 1, g, 1, a, 1, NULL));
            check_mode(mode);
            out.actions = fnv(out.actions, a, sizeof a);
            da = (int32_t)(a[0] * 64.0f); /* exact scaling, truncation: mode-independent */
            v = (7 * v) / 10 + da;
            x += v;
            s2[0] = (float)x / 1024.0f;
            s2[1] = (float)v / 1024.0f;
            memset(&tr, 0, sizeof tr);
            tr.size = sizeof tr;
            tr.reward = (float)(abs(x0 - 1024) - abs(x - 1024)) / 1024.0f;
            tr.cost = (x > 400 && x < 600) ? 1.0f : 0.0f;
            tr.next_obs = s2;
            tr.next_obs_len = OBS;
            tr.next_achieved_goal = s2;
            tr.next_achieved_goal_len = 1;
            tr.done = (uint8_t)(t + 1 == STEPS);
            OK(ites_agent_step(agent, &tr));
            check_mode(mode);
            memcpy(s, s2, sizeof s);
        }
        memset(&rep, 0, sizeof rep);
        rep.size = sizeof rep;
        OK(ites_agent_update(agent, &rep));
        check_mode(mode);
    }
    OK(ites_agent_digest(agent, &out.digest));
    ites_agent_free(agent);
    return out;
}

int main(void) {
    const int modes[4] = {FE_TONEAREST, FE_DOWNWARD, FE_UPWARD, FE_TOWARDZERO};
    const char *names[4] = {"to nearest", "downward", "upward", "toward zero"};
    outcome ref, o;
    int i;
    ref = train(FE_TONEAREST);
    for (i = 0; i < 4; i++) {
        CHECK(fesetround(modes[i]) == 0);
        o = train(modes[i]);
        CHECK(fesetround(FE_TONEAREST) == 0);
        printf("rounding %-11s actions %016llx digest %016llx\n", names[i], (unsigned long long)o.actions,
               (unsigned long long)o.digest);
        CHECK(o.actions == ref.actions && o.digest == ref.digest);
    }
#if defined(__GLIBC__) && defined(FE_ALL_EXCEPT)
    /* Unmasked exceptions: a trap inside the agent would kill the program. */
    feenableexcept(FE_INVALID | FE_DIVBYZERO | FE_OVERFLOW);
    o = train(FE_TONEAREST);
    CHECK(fegetexcept() == (FE_INVALID | FE_DIVBYZERO | FE_OVERFLOW));
    fedisableexcept(FE_ALL_EXCEPT);
    printf("exceptions unmasked: actions %016llx digest %016llx\n", (unsigned long long)o.actions,
           (unsigned long long)o.digest);
    CHECK(o.actions == ref.actions && o.digest == ref.digest);
#endif
    printf("ffi_fpenv: ok\n");
    return 0;
}
