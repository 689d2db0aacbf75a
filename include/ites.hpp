// ites.hpp: a C++17 RAII wrapper over libites (include/ites.h).
//
// - ites::Agent and ites::Env own their handles (move-only; the destructor frees).
// - Every failing call throws ites::Error, which carries the ites_status and the library's
//   message (ites_last_error). Nothing else is thrown except std::bad_alloc.
// - Buffers are any contiguous container with data() and size() (std::vector<float>,
//   std::array<float, N>, ...); lengths are checked by the library.
// - The threading contract is the C one: one thread at a time per object; distinct objects
//   are independent.
//
// Header-only; link libites as for C (docs/c-api.md).
#ifndef ITES_HPP
#define ITES_HPP

#include <cstdint>
#include <iterator>
#include <stdexcept>
#include <string>
#include <utility>
#include <vector>

#include "ites.h"

namespace ites {

/// A failed libites call.
class Error : public std::runtime_error {
public:
    Error(ites_status status, const std::string& message)
        : std::runtime_error(message), status_(status) {}
    /// The status the call returned.
    ites_status status() const noexcept { return status_; }

private:
    ites_status status_;
};

/// Throws ites::Error for anything but ITES_OK, with the thread's last-error message.
inline void check(ites_status s) {
    if (s == ITES_OK) return;
    char msg[ITES_ERROR_MESSAGE_MAX];
    size_t n = 0;
    std::string text = ites_status_str(s);
    if (ites_last_error(msg, sizeof msg, &n) == ITES_OK && n > 0) {
        text += ": ";
        text.append(msg, n);
    }
    throw Error(s, text);
}

/// The library's version string ("MAJOR.MINOR.PATCH").
inline std::string version() { return ites_version(); }

/// Zero-initialises an ABI struct and sets its leading size field.
template <class T>
T sized() {
    T v{};
    v.size = sizeof(T);
    return v;
}

/// The default configuration of `preset` for `algo` on `task`.
inline ites_config default_config(ites_preset preset, ites_algo algo, const ites_task& task) {
    ites_config c = sized<ites_config>();
    check(ites_config_default(preset, algo, &task, &c));
    return c;
}

/// Checks every field (throws an Error naming the field).
inline void validate(const ites_config& c) { check(ites_config_validate(&c)); }

/// The block size Agent::in_block needs for `c`.
inline size_t memory_size(const ites_config& c) {
    size_t n = 0;
    check(ites_agent_memory_size(&c, &n));
    return n;
}

/// The outcome of the host's physics step (the C++ face of ites_transition).
struct Step {
    float reward = 0.0f;
    float cost = 0.0f;
    const float* next_obs = nullptr;
    size_t next_obs_len = 0;
    const float* next_achieved_goal = nullptr;
    size_t next_achieved_goal_len = 0;
    bool done = false;
};

/// An ITES agent (owns an ites_agent*).
class Agent {
public:
    /// Creates an agent on the heap.
    Agent(const ites_config& c, uint64_t seed) { check(ites_agent_create(&c, seed, &h_)); }

    /// Creates an agent inside a caller block of at least memory_size(c) bytes, which must
    /// outlive the agent.
    static Agent in_block(const ites_config& c, uint64_t seed, void* block, size_t len) {
        ites_agent* h = nullptr;
        check(ites_agent_create_in(&c, seed, block, len, &h));
        return Agent(h);
    }

    Agent(Agent&& o) noexcept : h_(std::exchange(o.h_, nullptr)) {}
    Agent& operator=(Agent&& o) noexcept {
        if (this != &o) {
            ites_agent_free(h_);
            h_ = std::exchange(o.h_, nullptr);
        }
        return *this;
    }
    Agent(const Agent&) = delete;
    Agent& operator=(const Agent&) = delete;
    ~Agent() { ites_agent_free(h_); }

    template <class O, class A, class G>
    void begin_episode(const O& obs, const A& ag, const G& g, ites_mode mode) {
        check(ites_agent_begin_episode(h_, std::data(obs), std::size(obs), std::data(ag), std::size(ag),
                                       std::data(g), std::size(g), mode));
    }

    /// Writes the action into `action` and returns what else happened.
    template <class O, class A, class G, class Out>
    ites_act_info act(const O& obs, const A& ag, const G& g, Out& action) {
        ites_act_info info = sized<ites_act_info>();
        check(ites_agent_act(h_, std::data(obs), std::size(obs), std::data(ag), std::size(ag), std::data(g),
                             std::size(g), std::data(action), std::size(action), &info));
        return info;
    }

    void step(const Step& s) {
        ites_transition t = sized<ites_transition>();
        t.reward = s.reward;
        t.cost = s.cost;
        t.next_obs = s.next_obs;
        t.next_obs_len = s.next_obs_len;
        t.next_achieved_goal = s.next_achieved_goal;
        t.next_achieved_goal_len = s.next_achieved_goal_len;
        t.done = s.done ? 1 : 0;
        check(ites_agent_step(h_, &t));
    }

    /// step() from containers.
    template <class O, class A>
    void step(float reward, float cost, const O& next_obs, const A& next_ag, bool done) {
        step(Step{reward, cost, std::data(next_obs), std::size(next_obs), std::data(next_ag), std::size(next_ag),
                  done});
    }

    ites_update_report update() {
        ites_update_report r = sized<ites_update_report>();
        check(ites_agent_update(h_, &r));
        return r;
    }

    template <class O, class S>
    float safety(const O& obs, const S& subgoal) {
        float p = 0.0f;
        check(ites_agent_safety(h_, std::data(obs), std::size(obs), std::data(subgoal), std::size(subgoal), &p));
        return p;
    }

    uint64_t digest() const {
        uint64_t d = 0;
        check(ites_agent_digest(h_, &d));
        return d;
    }

    template <class Out>
    void subgoal(Out& out) const {
        check(ites_agent_subgoal(h_, std::data(out), std::size(out)));
    }

    /// The whole agent as a checkpoint (docs/checkpoints.md): an agent made from it with
    /// from_checkpoint() continues bit for bit.
    std::vector<unsigned char> checkpoint() const {
        size_t n = 0, w = 0;
        check(ites_agent_checkpoint_size(h_, &n));
        std::vector<unsigned char> buf(n);
        check(ites_agent_save_checkpoint(h_, buf.data(), buf.size(), &w));
        buf.resize(w);
        return buf;
    }

    /// Loads a checkpoint of an agent of the same configuration (unchanged on error).
    void load_checkpoint(const std::vector<unsigned char>& bytes) {
        check(ites_agent_load_checkpoint(h_, bytes.data(), bytes.size()));
    }

    /// The networks acting and safety() need, for deployment (see from_policy()).
    std::vector<unsigned char> policy() const {
        size_t n = 0, w = 0;
        check(ites_agent_save_policy(h_, nullptr, 0, &n));
        std::vector<unsigned char> buf(n);
        check(ites_agent_save_policy(h_, buf.data(), buf.size(), &w));
        buf.resize(w);
        return buf;
    }

    void save_checkpoint_file(const char* path) const { check(ites_agent_save_checkpoint_file(h_, path)); }
    void save_policy_file(const char* path) const { check(ites_agent_save_policy_file(h_, path)); }

    /// A new agent from a checkpoint (its configuration is the file's).
    static Agent from_checkpoint(const std::vector<unsigned char>& bytes) {
        ites_agent* h = nullptr;
        check(ites_agent_create_from_checkpoint(bytes.data(), bytes.size(), &h));
        return Agent(h);
    }

    /// An agent from a policy: evaluation episodes and safety(), bit for bit as the trained
    /// agent; training is refused.
    static Agent from_policy(const std::vector<unsigned char>& bytes) {
        ites_agent* h = nullptr;
        check(ites_agent_create_from_policy(bytes.data(), bytes.size(), &h));
        return Agent(h);
    }

    bool is_policy() const {
        bool p = false;
        check(ites_agent_is_policy(h_, &p));
        return p;
    }

    /// Starts recording this agent into the MCAP file `path`: every episode call until
    /// recorder_close() (or the destructor) is recorded, and `ites replay FILE` re-runs it bit
    /// for bit (docs/c-api.md, "Recording a run").
    void recorder_open(const std::string& path, const std::string& env_name, const std::string& env_version) {
        check(ites_agent_recorder_open(h_, path.c_str(), env_name.c_str(), env_version.c_str()));
    }

    /// Ends the recorded episode with the host's success (after its update) and writes it.
    void recorder_end_episode(bool success) { check(ites_agent_recorder_end_episode(h_, success)); }

    /// Throws the recording's write failure, if one happened.
    void recorder_status() const { check(ites_agent_recorder_status(h_)); }

    /// Finishes and closes the recording (the recorder is gone even when this throws).
    void recorder_close() { check(ites_agent_recorder_close(h_)); }

    /// The underlying handle (still owned by this object).
    ites_agent* get() const noexcept { return h_; }

private:
    explicit Agent(ites_agent* h) : h_(h) {}
    ites_agent* h_ = nullptr;
};

/// A built-in environment (owns an ites_env*), with its state buffers.
class Env {
public:
    Env(const std::string& name, uint64_t seed) {
        check(ites_env_create(name.c_str(), seed, &h_));
        spec_ = sized<ites_env_spec>();
        check(ites_env_get_spec(h_, &spec_));
        obs_.assign(spec_.obs_dim, 0.0f);
        ag_.assign(spec_.goal_dim, 0.0f);
        g_.assign(spec_.goal_dim, 0.0f);
    }
    Env(Env&& o) noexcept
        : h_(std::exchange(o.h_, nullptr)), spec_(o.spec_), obs_(std::move(o.obs_)), ag_(std::move(o.ag_)),
          g_(std::move(o.g_)) {}
    Env& operator=(Env&& o) noexcept {
        if (this != &o) {
            ites_env_free(h_);
            h_ = std::exchange(o.h_, nullptr);
            spec_ = o.spec_;
            obs_ = std::move(o.obs_);
            ag_ = std::move(o.ag_);
            g_ = std::move(o.g_);
        }
        return *this;
    }
    Env(const Env&) = delete;
    Env& operator=(const Env&) = delete;
    ~Env() { ites_env_free(h_); }

    const ites_env_spec& spec() const noexcept { return spec_; }

    /// The agent's task for this environment.
    ites_task task() const {
        ites_task t = sized<ites_task>();
        check(ites_env_get_task(h_, &t));
        return t;
    }

    /// Starts an episode; observation(), achieved_goal(), goal() hold its first state.
    void reset(ites_mode mode, uint32_t eval_task = 0) {
        check(ites_env_reset(h_, mode, eval_task, obs_.data(), obs_.size(), ag_.data(), ag_.size(), g_.data(),
                             g_.size()));
    }

    /// Applies an action; observation(), achieved_goal(), goal() hold the next state.
    template <class A>
    ites_env_step_result step(const A& action) {
        ites_env_step_result r = sized<ites_env_step_result>();
        check(ites_env_step(h_, std::data(action), std::size(action), &r, obs_.data(), obs_.size(), ag_.data(),
                            ag_.size(), g_.data(), g_.size()));
        return r;
    }

    const std::vector<float>& observation() const noexcept { return obs_; }
    const std::vector<float>& achieved_goal() const noexcept { return ag_; }
    const std::vector<float>& goal() const noexcept { return g_; }
    ites_env* get() const noexcept { return h_; }

private:
    ites_env* h_ = nullptr;
    ites_env_spec spec_{};
    std::vector<float> obs_, ag_, g_;
};

}  // namespace ites

#endif  // ITES_HPP
