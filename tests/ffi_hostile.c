/* Hostile calls through the C ABI: each gets its documented status, nothing is written on
 * failure, and the agent that received them behaves exactly like a twin that did not. */
#include <math.h>

#include "ffi_common.h"

static ites_agent *fake_handle(void) {
    static int dummy;
    return (ites_agent *)(void *)&dummy;
}

int main(void) {
    test_env t;
    ites_config cfg, bad;
    ites_agent *agent = NULL, *twin = NULL, *poisoned = NULL, *out;
    float *nan_obs, *twin_action, sg[2] = {0.1f, 0.2f}, p = 123.0f;
    uint64_t d1 = 0, d2 = 0;
    unsigned i, steps = 0;
    uint32_t code = 99;

    test_env_open(&t, "PointGoal1", 5);
    cfg = test_config(&t, ITES_PRESET_TINY, ITES_ALGO_ITES);
    cfg.schedule.exploration_steps = 60;
    OK(ites_agent_create(&cfg, 5, &agent));
    OK(ites_agent_create(&cfg, 5, &twin));

    /* --- NULL to free, NULL handles, NULL buffers. */
    ites_agent_free(NULL);
    ites_env_free(NULL);
    EXPECT(ITES_NULL_ARGUMENT, ites_agent_digest(NULL, &d1));
    EXPECT_MESSAGE("agent is NULL");
    EXPECT(ITES_NULL_ARGUMENT, ites_agent_act(NULL, t.obs, 30, t.ag, 2, t.g, 2, t.action, 2, NULL));
    EXPECT(ITES_NULL_ARGUMENT, ites_agent_step(NULL, NULL));
    EXPECT(ITES_NULL_ARGUMENT, ites_agent_update(NULL, NULL));
    EXPECT(ITES_NULL_ARGUMENT, ites_env_step(NULL, t.action, 2, NULL, NULL, 0, NULL, 0, NULL, 0));
    EXPECT(ITES_NULL_ARGUMENT, ites_agent_digest(agent, NULL));
    EXPECT(ITES_NULL_ARGUMENT, ites_agent_create(&cfg, 1, NULL));
    EXPECT(ITES_NULL_ARGUMENT, ites_agent_create(NULL, 1, &out));
    EXPECT(ITES_NULL_ARGUMENT, ites_config_validate(NULL));
    EXPECT(ITES_NULL_ARGUMENT, ites_env_create(NULL, 1, NULL));
    EXPECT(ITES_NULL_ARGUMENT, ites_last_error(NULL, 10, NULL));

    /* --- Calls in the wrong state. */
    EXPECT(ITES_BAD_STATE, ites_agent_act(agent, t.obs, 30, t.ag, 2, t.g, 2, t.action, 2, NULL));
    EXPECT_MESSAGE("begin_episode");
    OK(ites_env_reset(t.env, ITES_MODE_TRAIN, 0, t.obs, 30, t.ag, 2, t.g, 2));
    OK(ites_agent_begin_episode(agent, t.obs, 30, t.ag, 2, t.g, 2, ITES_MODE_TRAIN));
    OK(ites_agent_begin_episode(twin, t.obs, 30, t.ag, 2, t.g, 2, ITES_MODE_TRAIN));
    {
        ites_transition tr;
        tr.size = sizeof tr;
        tr.reward = 0.0f;
        tr.cost = 0.0f;
        tr.next_obs = t.obs;
        tr.next_obs_len = 30;
        tr.next_achieved_goal = t.ag;
        tr.next_achieved_goal_len = 2;
        tr.done = 0;
        EXPECT(ITES_BAD_STATE, ites_agent_step(agent, &tr));
        EXPECT_MESSAGE("act before step");
    }

    /* --- Wrong lengths, NULL buffers, NaN observations: nothing written. */
    for (i = 0; i < 2; i++) t.action[i] = 42.0f;
    EXPECT(ITES_WRONG_LENGTH, ites_agent_act(agent, t.obs, 29, t.ag, 2, t.g, 2, t.action, 2, NULL));
    EXPECT_MESSAGE("obs has length 29, expected 30");
    EXPECT(ITES_WRONG_LENGTH, ites_agent_act(agent, t.obs, 30, t.ag, 3, t.g, 2, t.action, 2, NULL));
    EXPECT(ITES_WRONG_LENGTH, ites_agent_act(agent, t.obs, 30, t.ag, 2, t.g, 2, t.action, 1, NULL));
    EXPECT(ITES_NULL_ARGUMENT, ites_agent_act(agent, NULL, 30, t.ag, 2, t.g, 2, t.action, 2, NULL));
    EXPECT_MESSAGE("obs is NULL");
    EXPECT(ITES_NULL_ARGUMENT, ites_agent_act(agent, t.obs, 30, t.ag, 2, t.g, 2, NULL, 2, NULL));
    nan_obs = malloc(30 * sizeof(float));
    CHECK(nan_obs != NULL);
    memcpy(nan_obs, t.obs, 30 * sizeof(float));
    nan_obs[3] = NAN;
    EXPECT(ITES_NON_FINITE, ites_agent_act(agent, nan_obs, 30, t.ag, 2, t.g, 2, t.action, 2, NULL));
    EXPECT_MESSAGE("obs[3] is not finite");
    nan_obs[3] = INFINITY;
    EXPECT(ITES_NON_FINITE, ites_agent_begin_episode(agent, nan_obs, 30, t.ag, 2, t.g, 2, ITES_MODE_TRAIN));
    EXPECT(ITES_NON_FINITE, ites_agent_safety(agent, nan_obs, 30, sg, 2, &p));
    CHECK(p == 123.0f);
    CHECK(t.action[0] == 42.0f && t.action[1] == 42.0f);

    /* --- Wrong struct sizes. */
    {
        ites_act_info info;
        ites_update_report rep;
        info.size = sizeof info + 8;
        EXPECT(ITES_STRUCT_SIZE, ites_agent_act(agent, t.obs, 30, t.ag, 2, t.g, 2, t.action, 2, &info));
        EXPECT_MESSAGE("info->size");
        rep.size = 8;
        EXPECT(ITES_STRUCT_SIZE, ites_agent_update(agent, &rep));
        bad = cfg;
        bad.size = sizeof bad - 4;
        EXPECT(ITES_STRUCT_SIZE, ites_config_validate(&bad));
        bad = cfg;
        bad.task.size = 0;
        EXPECT(ITES_STRUCT_SIZE, ites_config_validate(&bad));
        EXPECT_MESSAGE("task.size");
    }
    CHECK(t.action[0] == 42.0f);

    /* --- Out-of-range settings; failed creates leave *out unchanged. */
    bad = cfg;
    bad.controller.td3.gamma = 1.0f;
    EXPECT(ITES_INVALID_CONFIG, ites_config_validate(&bad));
    EXPECT_MESSAGE("controller.td3.gamma");
    out = fake_handle();
    EXPECT(ITES_INVALID_CONFIG, ites_agent_create(&bad, 1, &out));
    CHECK(out == fake_handle());
    bad = cfg;
    bad.world_model.elites = bad.world_model.members + 1;
    EXPECT(ITES_INVALID_CONFIG, ites_config_validate(&bad));
    EXPECT_MESSAGE("world_model.elites");
    bad = cfg;
    bad.task.goal_in_obs[1] = 30;
    EXPECT(ITES_INVALID_CONFIG, ites_config_validate(&bad));
    EXPECT_MESSAGE("task.goal_in_obs");
    bad = cfg;
    bad.task.action_dim = ITES_MAX_ACTION_DIM + 1;
    EXPECT(ITES_INVALID_CONFIG, ites_config_validate(&bad));
    EXPECT_MESSAGE("task.action_dim");
    bad = cfg;
    bad.manager.td3.hidden.count = ITES_MAX_LAYERS + 1;
    EXPECT(ITES_INVALID_CONFIG, ites_config_validate(&bad));
    EXPECT_MESSAGE("manager.td3.hidden.count");
    bad = cfg;
    bad.preset = 17;
    EXPECT(ITES_INVALID_CONFIG, ites_config_validate(&bad));
    EXPECT_MESSAGE("config.preset");
    bad = cfg;
    bad.algo = 8;
    EXPECT(ITES_INVALID_CONFIG, ites_config_validate(&bad));
    bad = cfg;
    bad.pid.alpha_p = 1.5;
    EXPECT(ITES_INVALID_CONFIG, ites_config_validate(&bad));
    EXPECT_MESSAGE("pid.alpha_p");
    bad = cfg;
    bad.manager.td3.actor_lr = NAN;
    EXPECT(ITES_INVALID_CONFIG, ites_config_validate(&bad));
    EXPECT_MESSAGE("manager.td3.actor_lr");
    {
        ites_task task;
        memset(&task, 0, sizeof task);
        task.size = sizeof task;
        OK(ites_env_get_task(t.env, &task));
        bad.size = sizeof bad;
        EXPECT(ITES_INVALID_ARGUMENT, ites_config_default(99, ITES_ALGO_ITES, &task, &bad));
        EXPECT(ITES_INVALID_ARGUMENT, ites_config_default(ITES_PRESET_TINY, 99, &task, &bad));
    }
    EXPECT(ITES_INVALID_ARGUMENT, ites_agent_begin_episode(agent, t.obs, 30, t.ag, 2, t.g, 2, 7));
    EXPECT_MESSAGE("mode");
    EXPECT(ITES_UNKNOWN_NAME, ites_preset_from_name("huge", &code));
    EXPECT(ITES_UNKNOWN_NAME, ites_algo_from_name("ppo", &code));
    CHECK(code == 99);
    OK(ites_algo_from_name("TD3-LAG", &code));
    CHECK(code == ITES_ALGO_TD3_LAG);
    OK(ites_preset_from_name("safety-gym", &code));
    CHECK(code == ITES_PRESET_SAFETY_GYM);
    {
        ites_env *e = NULL;
        EXPECT(ITES_UNKNOWN_NAME, ites_env_create("PointGoal9", 1, &e));
        EXPECT_MESSAGE("PointGoal9");
        CHECK(e == NULL);
        /* Calls after the failed create get the NULL handle. */
        EXPECT(ITES_NULL_ARGUMENT, ites_env_reset(e, ITES_MODE_TRAIN, 0, NULL, 0, NULL, 0, NULL, 0));
        ites_env_free(e);
    }
    {
        ites_agent *a = NULL;
        bad = cfg;
        bad.cost_model.lr = -1.0f;
        EXPECT(ITES_INVALID_CONFIG, ites_agent_create(&bad, 3, &a));
        CHECK(a == NULL);
        EXPECT(ITES_NULL_ARGUMENT, ites_agent_begin_episode(a, t.obs, 30, t.ag, 2, t.g, 2, ITES_MODE_TRAIN));
        EXPECT(ITES_NULL_ARGUMENT, ites_agent_digest(a, &d1));
        ites_agent_free(a);
    }

    /* --- A block that is too small. */
    {
        size_t need = 0;
        void *block;
        ites_agent *a = NULL;
        OK(ites_agent_memory_size(&cfg, &need));
        CHECK(need > 1000);
        block = malloc(need / 4);
        CHECK(block != NULL);
        EXPECT(ITES_BUFFER_TOO_SMALL, ites_agent_create_in(&cfg, 3, block, need / 4, &a));
        EXPECT_MESSAGE("too small");
        CHECK(a == NULL);
        EXPECT(ITES_NULL_ARGUMENT, ites_agent_create_in(&cfg, 3, NULL, need, &a));
        free(block);
    }

    /* --- The last-error buffer. */
    {
        char small[8];
        size_t n = 0;
        EXPECT(ITES_WRONG_LENGTH, ites_agent_act(agent, t.obs, 1, t.ag, 2, t.g, 2, t.action, 2, NULL));
        size_t full = 0;
        EXPECT(ITES_BUFFER_TOO_SMALL, ites_last_error(small, sizeof small, &n));
        /* *written is the full length; the buffer holds a NUL-terminated prefix. */
        CHECK(n > 7 && small[7] == '\0' && strncmp(small, "obs has", 7) == 0);
        /* Asking the length: NULL buffer, length 0. */
        OK(ites_last_error(NULL, 0, &full));
        CHECK(full == n);
        OK(ites_last_error(small, 0, &full));
        CHECK(full == n);
        CHECK(strcmp(ites_status_str(ITES_OK), "ok") == 0);
        CHECK(strcmp(ites_status_str(ITES_WRONG_LENGTH), "wrong length") == 0);
        CHECK(strcmp(ites_status_str(12345u), "unknown status") == 0);
    }

    /* --- Environment misuse. */
    {
        ites_env_step_result r;
        float act3[3] = {0, 0, 0}, nan_act[2];
        char name[ITES_ENV_NAME_MAX];
        size_t n = 0;
        nan_act[0] = NAN;
        nan_act[1] = 0.0f;
        r.size = sizeof r;
        EXPECT(ITES_WRONG_LENGTH, ites_env_step(t.env, act3, 3, &r, NULL, 0, NULL, 0, NULL, 0));
        EXPECT(ITES_NON_FINITE, ites_env_step(t.env, nan_act, 2, &r, NULL, 0, NULL, 0, NULL, 0));
        EXPECT(ITES_WRONG_LENGTH, ites_env_step(t.env, act3, 2, &r, t.obs2, 31, NULL, 0, NULL, 0));
        r.size = 1;
        EXPECT(ITES_STRUCT_SIZE, ites_env_step(t.env, act3, 2, &r, NULL, 0, NULL, 0, NULL, 0));
        EXPECT(ITES_WRONG_LENGTH, ites_env_observation(t.env, t.obs2, 2));
        EXPECT(ITES_INVALID_ARGUMENT, ites_env_reset(t.env, 5, 0, NULL, 0, NULL, 0, NULL, 0));
        EXPECT(ITES_INVALID_ARGUMENT, ites_env_name(ites_env_count(), name, sizeof name, &n));
        EXPECT(ITES_BUFFER_TOO_SMALL, ites_env_name(0, name, 3, &n));
        CHECK(n == strlen("PointGoal1") && name[2] == '\0' && strncmp(name, "Po", 2) == 0);
        OK(ites_env_name(0, NULL, 0, &n));
        CHECK(n == strlen("PointGoal1"));
        OK(ites_env_name(0, name, sizeof name, &n));
        CHECK(n == strlen(name) && n > 0);
    }

    /* --- A panic poisons only its handle. */
    OK(ites_agent_create(&cfg, 9, &poisoned));
    EXPECT(ITES_PANIC, ites_debug_panic(poisoned));
    EXPECT_MESSAGE("ites_debug_panic");
    EXPECT(ITES_POISONED, ites_agent_digest(poisoned, &d1));
    EXPECT(ITES_POISONED, ites_agent_begin_episode(poisoned, t.obs, 30, t.ag, 2, t.g, 2, ITES_MODE_TRAIN));
    EXPECT_MESSAGE("poisoned");
    ites_agent_free(poisoned);

    /* --- The agent still works, exactly like its twin: same actions, same digest. */
    twin_action = calloc(2, sizeof(float));
    CHECK(twin_action != NULL);
    for (;;) {
        ites_env_step_result r;
        ites_transition tr;
        int done;
        OK(ites_agent_act(agent, t.obs, 30, t.ag, 2, t.g, 2, t.action, 2, NULL));
        OK(ites_agent_act(twin, t.obs, 30, t.ag, 2, t.g, 2, twin_action, 2, NULL));
        CHECK(memcmp(t.action, twin_action, 2 * sizeof(float)) == 0);
        r.size = sizeof r;
        OK(ites_env_step(t.env, t.action, 2, &r, t.obs2, 30, t.ag2, 2, t.g2, 2));
        steps++;
        done = steps == 120;
        tr.size = sizeof tr;
        tr.reward = r.reward;
        tr.cost = r.cost;
        tr.next_obs = t.obs2;
        tr.next_obs_len = 30;
        tr.next_achieved_goal = t.ag2;
        tr.next_achieved_goal_len = 2;
        tr.done = (uint8_t)done;
        if (steps == 50) {
            /* A non-finite reward or observation in a transition is refused. */
            ites_transition badtr = tr;
            badtr.reward = NAN;
            EXPECT(ITES_NON_FINITE, ites_agent_step(agent, &badtr));
            badtr = tr;
            badtr.next_obs = nan_obs;
            EXPECT(ITES_NON_FINITE, ites_agent_step(agent, &badtr));
            {
                /* A huge finite value (1e20 would overflow the networks into NaN for good)
                 * and a negative cost are refused too; the agent stays the twin's equal. */
                float huge_obs[30];
                memcpy(huge_obs, t.obs2, sizeof huge_obs);
                huge_obs[3] = 1e20f;
                badtr = tr;
                badtr.next_obs = huge_obs;
                EXPECT(ITES_OUT_OF_RANGE, ites_agent_step(agent, &badtr));
                EXPECT_MESSAGE("next_obs[3]");
                badtr = tr;
                badtr.cost = -1.0f;
                EXPECT(ITES_OUT_OF_RANGE, ites_agent_step(agent, &badtr));
            }
            badtr = tr;
            badtr.next_achieved_goal_len = 1;
            EXPECT(ITES_WRONG_LENGTH, ites_agent_step(agent, &badtr));
            badtr = tr;
            badtr.size = 0;
            EXPECT(ITES_STRUCT_SIZE, ites_agent_step(agent, &badtr));
        }
        OK(ites_agent_step(agent, &tr));
        OK(ites_agent_step(twin, &tr));
        memcpy(t.obs, t.obs2, 30 * sizeof(float));
        memcpy(t.ag, t.ag2, 2 * sizeof(float));
        memcpy(t.g, t.g2, 2 * sizeof(float));
        if (done) break;
    }
    {
        ites_update_report r1, r2;
        r1.size = sizeof r1;
        r2.size = sizeof r2;
        OK(ites_agent_update(agent, &r1));
        OK(ites_agent_update(twin, &r2));
        CHECK(r1.warm_up && r1.pretrain_rounds == 1);
        CHECK(r1.total_steps == 120 && r2.total_steps == 120);
        OK(ites_agent_digest(agent, &d1));
        OK(ites_agent_digest(twin, &d2));
        CHECK(d1 == d2);
    }

    free(nan_obs);
    free(twin_action);
    ites_agent_free(agent);
    ites_agent_free(twin);
    test_env_close(&t);
    printf("ffi_hostile: ok\n");
    return 0;
}
