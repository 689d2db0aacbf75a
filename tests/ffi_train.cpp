// Trains ITES on the built-in PointGoal1 through ites.hpp for a short budget and checks that
// episodes run, costs come back, updates happen, errors arrive as ites::Error, and the RAII
// handles behave (moves, replay with the same seed, checkpoints, and, given a folder, a
// recording that the harness replays). Built with -std=c++17 -Werror and
// ASan + UBSan (ffi/tests/c_programs.rs).
#include <cmath>
#include <cstdio>
#include <cstdlib>
#include <cstring>
#include <vector>

#include "ites.hpp"

#define CHECK(cond)                                                                  \
    do {                                                                             \
        if (!(cond)) {                                                               \
            std::fprintf(stderr, "%s:%d: CHECK failed: %s\n", __FILE__, __LINE__, #cond); \
            std::exit(1);                                                            \
        }                                                                            \
    } while (0)

namespace {

struct Result {
    std::vector<float> actions;
    std::vector<uint64_t> digests;
    double cost = 0.0;
};

constexpr unsigned kEpisodes = 3;
constexpr unsigned kSteps = 200;

Result train(uint64_t seed) {
    ites::Env env("PointGoal1", seed);
    ites_config cfg = ites::default_config(ITES_PRESET_TINY, ITES_ALGO_ITES, env.task());
    cfg.schedule.exploration_steps = kSteps;
    ites::validate(cfg);
    ites::Agent agent(cfg, seed);
    ites::Agent moved = std::move(agent);  // the handle moves, the old object is empty
    CHECK(agent.get() == nullptr && moved.get() != nullptr);
    Result res;
    std::vector<float> obs, ag, g, action(env.spec().action_dim);
    for (unsigned ep = 0; ep < kEpisodes; ++ep) {
        env.reset(ITES_MODE_TRAIN);
        obs = env.observation();
        ag = env.achieved_goal();
        g = env.goal();
        moved.begin_episode(obs, ag, g, ITES_MODE_TRAIN);
        double ep_return = 0.0, ep_cost = 0.0;
        unsigned subgoals = 0;
        for (unsigned i = 0; i < kSteps; ++i) {
            ites_act_info info = moved.act(obs, ag, g, action);
            subgoals += info.new_subgoal;
            CHECK(info.warm_up == (ep == 0));
            res.actions.insert(res.actions.end(), action.begin(), action.end());
            ites_env_step_result r = env.step(action);
            CHECK(r.cost >= 0.0f && r.cost <= 2.0f);
            ep_return += r.reward;
            ep_cost += r.cost;
            moved.step(r.reward, r.cost, env.observation(), env.achieved_goal(), i + 1 == kSteps);
            obs = env.observation();
            ag = env.achieved_goal();
            g = env.goal();
        }
        ites_update_report rep = moved.update();
        std::printf("seed %llu episode %u: return %.3f cost %.0f subgoals %u controller %u manager %u\n",
                    static_cast<unsigned long long>(seed), ep, ep_return, ep_cost, subgoals,
                    rep.controller_iterations, rep.manager_iterations);
        CHECK(subgoals >= kSteps / cfg.manager.period);
        CHECK(rep.total_steps == static_cast<uint64_t>(ep + 1) * kSteps);
        if (ep == 0) {
            CHECK(rep.warm_up && rep.pretrain_rounds == cfg.schedule.pretrain_rounds);
        } else {
            CHECK(!rep.warm_up && rep.controller_iterations == kSteps && rep.manager_iterations > 0);
            CHECK(std::isfinite(rep.controller_critic_loss) && std::isfinite(rep.manager_critic_loss));
        }
        res.cost += ep_cost;
        res.digests.push_back(moved.digest());
    }
    CHECK(res.digests.front() != res.digests.back());
    float p = moved.safety(obs, std::vector<float>{0.3f, 0.3f});
    CHECK(p >= 0.0f && p <= 1.0f);
    std::vector<float> sg(2);
    moved.subgoal(sg);
    CHECK(std::isfinite(sg[0]) && std::isfinite(sg[1]));
    return res;
}

}  // namespace

int main(int argc, char** argv) {
    CHECK(ites::version() == std::to_string(ITES_VERSION_MAJOR) + "." + std::to_string(ITES_VERSION_MINOR) + "." +
                                 std::to_string(ITES_VERSION_PATCH));

    Result a = train(3), b = train(3);
    CHECK(a.actions.size() == b.actions.size());
    CHECK(std::memcmp(a.actions.data(), b.actions.data(), a.actions.size() * sizeof(float)) == 0);
    CHECK(a.digests == b.digests);

    // Errors arrive as ites::Error with the status and the library's message.
    bool threw = false;
    try {
        ites::Env bad("NoSuchEnv", 1);
    } catch (const ites::Error& e) {
        threw = true;
        CHECK(e.status() == ITES_UNKNOWN_NAME);
        CHECK(std::strstr(e.what(), "NoSuchEnv") != nullptr);
    }
    CHECK(threw);
    threw = false;
    try {
        ites::Env env("PointGoal1", 1);
        ites_config cfg = ites::default_config(ITES_PRESET_TINY, ITES_ALGO_ITES, env.task());
        cfg.controller.td3.tau = 0.0f;
        ites::Agent agent(cfg, 1);
    } catch (const ites::Error& e) {
        threw = true;
        CHECK(e.status() == ITES_INVALID_CONFIG);
        CHECK(std::strstr(e.what(), "controller.td3.tau") != nullptr);
    }
    CHECK(threw);
    threw = false;
    try {
        ites::Env env("PointGoal1", 1);
        ites_config cfg = ites::default_config(ITES_PRESET_TINY, ITES_ALGO_ITES, env.task());
        ites::Agent agent(cfg, 1);
        env.reset(ITES_MODE_TRAIN);
        agent.begin_episode(env.observation(), env.achieved_goal(), env.goal(), ITES_MODE_EVAL);
        std::vector<float> short_action(1);
        agent.act(env.observation(), env.achieved_goal(), env.goal(), short_action);
    } catch (const ites::Error& e) {
        threw = true;
        CHECK(e.status() == ITES_WRONG_LENGTH);
    }
    CHECK(threw);

    // An agent inside a caller block.
    {
        ites::Env env("PointGoal1", 4);
        ites_config cfg = ites::default_config(ITES_PRESET_TINY, ITES_ALGO_TD3_LAG, env.task());
        std::vector<unsigned char> block(ites::memory_size(cfg));
        ites::Agent agent = ites::Agent::in_block(cfg, 4, block.data(), block.size());
        ites::Agent heap(cfg, 4);
        CHECK(agent.digest() == heap.digest());
    }
    // A checkpoint through the wrapper: the copy continues like the original; a policy acts
    // like it in an evaluation episode and refuses to train.
    {
        ites::Env env("PointGoal1", 5);
        ites_config cfg = ites::default_config(ITES_PRESET_TINY, ITES_ALGO_ITES, env.task());
        ites::Agent agent(cfg, 5);
        std::vector<float> act(env.spec().action_dim), act2(env.spec().action_dim);
        for (int e = 0; e < 2; ++e) {
            env.reset(ITES_MODE_TRAIN);
            agent.begin_episode(env.observation(), env.achieved_goal(), env.goal(), ITES_MODE_TRAIN);
            for (bool done = false; !done;) {
                agent.act(env.observation(), env.achieved_goal(), env.goal(), act);
                auto s = env.step(act);
                done = s.terminated || s.truncated;
                agent.step(s.reward, s.cost, env.observation(), env.achieved_goal(), done);
            }
            agent.update();
        }
        ites::Agent copy = ites::Agent::from_checkpoint(agent.checkpoint());
        CHECK(copy.digest() == agent.digest());
        CHECK(copy.checkpoint() == agent.checkpoint());
        ites::Agent pilot = ites::Agent::from_policy(agent.policy());
        CHECK(pilot.is_policy() && !agent.is_policy());
        env.reset(ITES_MODE_EVAL);
        agent.begin_episode(env.observation(), env.achieved_goal(), env.goal(), ITES_MODE_EVAL);
        pilot.begin_episode(env.observation(), env.achieved_goal(), env.goal(), ITES_MODE_EVAL);
        agent.act(env.observation(), env.achieved_goal(), env.goal(), act);
        pilot.act(env.observation(), env.achieved_goal(), env.goal(), act2);
        CHECK(std::memcmp(act.data(), act2.data(), act.size() * sizeof(float)) == 0);
        bool refused = false;
        try {
            pilot.begin_episode(env.observation(), env.achieved_goal(), env.goal(), ITES_MODE_TRAIN);
        } catch (const ites::Error& e) {
            refused = e.status() == ITES_BAD_STATE;
        }
        CHECK(refused);
    }
    // A recording through the wrapper (into DIR/cpp.mcap when a folder is given; the
    // harness replays it); a closed one is gone; a policy agent cannot be recorded.
    if (argc > 1) {
        ites::Env env("HazardReach", 6);
        ites_config cfg = ites::default_config(ITES_PRESET_TINY, ITES_ALGO_ITES, env.task());
        cfg.schedule.exploration_steps = env.spec().max_episode_steps;
        ites::Agent agent(cfg, 6);
        const std::string path = std::string(argv[1]) + "/cpp.mcap";
        agent.recorder_open(path, "HazardReach", "ites_env_create seed 6");
        std::vector<float> act(env.spec().action_dim);
        for (int e = 0; e < 3; ++e) {
            env.reset(ITES_MODE_TRAIN);
            agent.begin_episode(env.observation(), env.achieved_goal(), env.goal(), ITES_MODE_TRAIN);
            bool met = false;
            for (bool done = false; !done;) {
                agent.act(env.observation(), env.achieved_goal(), env.goal(), act);
                auto s = env.step(act);
                done = s.terminated || s.truncated;
                met = met || s.goal_met;
                agent.step(s.reward, s.cost, env.observation(), env.achieved_goal(), done);
            }
            agent.update();
            if (e < 2) agent.recorder_end_episode(met);
        }
        agent.recorder_status();
        agent.recorder_close();
        bool refused = false;
        try {
            agent.recorder_status();
        } catch (const ites::Error& e) {
            refused = e.status() == ITES_BAD_STATE;
        }
        CHECK(refused);
        refused = false;
        try {
            ites::Agent pilot = ites::Agent::from_policy(agent.policy());
            pilot.recorder_open(std::string(argv[1]) + "/never.mcap", "HazardReach", "");
        } catch (const ites::Error& e) {
            refused = e.status() == ITES_BAD_STATE;
        }
        CHECK(refused);
        std::printf("recorded digest %016llx\n", static_cast<unsigned long long>(agent.digest()));
    }
    std::printf("training cost %.0f; ffi_train.cpp: ok\n", a.cost);
    return 0;
}
