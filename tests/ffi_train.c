/* Trains ITES on the built-in PointGoal1 through libites for a short budget and checks that
 * episodes run, costs come back and updates happen. Built with -std=c11 -pedantic -Werror and
 * ASan + UBSan, linked statically and dynamically (ffi/tests/c_programs.rs). */
#include "ffi_common.h"

#define STR_(x) #x
#define STR(x) STR_(x)

int main(void) {
    test_env t;
    ites_config cfg;
    ites_agent *agent = NULL;
    uint64_t digest0 = 0, digest = 0;
    unsigned ep, episodes = 4, max_steps = 250, learning_updates = 0, pretrain = 0;
    double total_cost = 0.0;

    /* The header and the library agree on the version. */
    CHECK(strcmp(ites_version(),
                 STR(ITES_VERSION_MAJOR) "." STR(ITES_VERSION_MINOR) "." STR(ITES_VERSION_PATCH)) == 0);
    CHECK(ites_version_number() ==
          ITES_VERSION_MAJOR * 10000u + ITES_VERSION_MINOR * 100u + ITES_VERSION_PATCH);

    test_env_open(&t, "PointGoal1", 11);
    CHECK(t.spec.obs_dim == 30 && t.spec.goal_dim == 2 && t.spec.action_dim == 2);
    CHECK(strcmp(t.spec.name, "PointGoal1") == 0);
    CHECK(t.spec.max_episode_steps == 500 && t.spec.cost_limit == 40.0f);

    cfg = test_config(&t, ITES_PRESET_TINY, ITES_ALGO_ITES);
    cfg.schedule.exploration_steps = max_steps; /* the first episode is the warm-up */
    cfg.schedule.eval_every_steps = 2 * max_steps;
    OK(ites_config_validate(&cfg));
    OK(ites_agent_create(&cfg, 11, &agent));
    OK(ites_agent_digest(agent, &digest0));

    for (ep = 0; ep < episodes; ep++) {
        ites_update_report rep;
        episode_stats st = run_episode(agent, &t, ITES_MODE_TRAIN, 0, max_steps, NULL);
        memset(&rep, 0, sizeof rep);
        rep.size = sizeof rep;
        OK(ites_agent_update(agent, &rep));
        CHECK(st.steps == max_steps);
        CHECK(st.new_subgoals >= max_steps / cfg.manager.period);
        CHECK(st.cost >= 0.0 && st.cost <= 2.0 * st.steps);
        total_cost += st.cost;
        printf("episode %u: steps %u return %.3f cost %.0f goals %u warm-up %u | controller %u manager %u "
               "cost-model %u wm %d lambda %.3g eval_due %d\n",
               ep, st.steps, st.reward, st.cost, st.goals, st.warm_up_steps, rep.controller_iterations,
               rep.manager_iterations, rep.cost_model_iterations, (int)rep.world_model_trained, rep.lambda,
               (int)rep.eval_due);
        CHECK(rep.total_steps == (uint64_t)(ep + 1) * max_steps);
        if (ep == 0) {
            /* Warm-up: random actions, then the pretraining rounds. */
            CHECK(st.warm_up_steps == st.steps);
            CHECK(rep.warm_up && rep.pretrain_rounds == cfg.schedule.pretrain_rounds);
            CHECK(rep.world_model_trained);
            pretrain++;
        } else {
            CHECK(!rep.warm_up && st.warm_up_steps == 0);
            CHECK(rep.controller_iterations == max_steps);
            CHECK(rep.cost_model_iterations == max_steps);
            CHECK(rep.manager_iterations > 0);
            CHECK(rep.episodes == ep);
            CHECK(rep.controller_critic_loss == rep.controller_critic_loss); /* not NaN */
            learning_updates++;
        }
    }
    OK(ites_agent_digest(agent, &digest));
    CHECK(digest != digest0);
    CHECK(pretrain == 1 && learning_updates == episodes - 1);

    /* An evaluation episode stores nothing and trains nothing. */
    {
        ites_update_report rep;
        uint64_t d2 = 0;
        episode_stats st = run_episode(agent, &t, ITES_MODE_EVAL, 0, 100, NULL);
        CHECK(st.steps == 100 && st.warm_up_steps == 0);
        rep.size = sizeof rep;
        OK(ites_agent_update(agent, &rep));
        CHECK(rep.controller_iterations == 0 && rep.total_steps == (uint64_t)episodes * max_steps);
        OK(ites_agent_digest(agent, &d2));
        CHECK(d2 == digest);
    }

    /* The safety verdict is a probability. */
    {
        float sg[2] = {0.5f, -0.5f}, p = -1.0f;
        OK(ites_agent_safety(agent, t.obs, t.spec.obs_dim, sg, 2, &p));
        CHECK(p >= 0.0f && p <= 1.0f);
    }
    printf("total training cost %.0f, digest %016llx\n", total_cost, (unsigned long long)digest);

    ites_agent_free(agent);
    test_env_close(&t);
    printf("ffi_train: ok\n");
    return 0;
}
