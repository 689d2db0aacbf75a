/* Checkpoints and policies through the C ABI, across processes. One program, three modes:
 *
 *   ffi_checkpoint plain        trains to step N without saving anything;
 *   ffi_checkpoint save DIR     trains to step K (mid-episode), saves DIR/agent.ckpt and the
 *                               host's log of the actions so far (DIR/actions.bin), continues
 *                               to N, saves DIR/agent.policy;
 *   ffi_checkpoint load DIR     (another process) replays the environment with the logged
 *                               actions to step K, loads DIR/agent.ckpt three ways (a heap
 *                               agent from the file, a load into an agent made with another
 *                               seed, an agent in a caller block), refuses hostile files, and
 *                               continues to N; then evaluates the policy of DIR/agent.policy.
 *
 * Each mode prints the same "result" lines: the digest at K and at N, a hash of the action
 * bytes of steps 0..N, and hashes of the action and safety bytes of evaluation episodes of
 * the trained agent and of an agent made from its policy. The harness (ffi/tests/c_programs.rs)
 * checks that the three processes print the same lines: a checkpoint resumes training bit for
 * bit, and a policy acts as the agent that saved it. */
#include "ffi_common.h"

#define EPISODE 100     /* steps per training episode; each ends with an update */
#define EXPLORE 100     /* random warm-up steps */
#define K 250           /* the checkpoint: 50 steps into the third episode */
#define N 400           /* the end: after the fourth episode's update */
#define SEED 31
#define EVAL_SEED 77
#define EVAL_EPISODES 2
#define EVAL_STEPS 60
#define MAX_AGENTS 3

static uint64_t fnv(uint64_t h, const void *p, size_t n) {
    const unsigned char *b = p;
    size_t i;
    for (i = 0; i < n; i++) {
        h ^= b[i];
        h *= 0x100000001b3ULL;
    }
    return h;
}
#define FNV_START 0xcbf29ce484222325ULL

typedef struct {
    test_env env;
    ites_agent *agents[MAX_AGENTS]; /* driven in lockstep with the same inputs */
    unsigned count;                 /* 0: replay the logged actions without an agent */
    float *actions;                 /* N * action_dim: every step's action */
} run;

/* Steps from..to of the training run: episodes of EPISODE steps, each ending with an update.
 * Every agent gets the same inputs and must choose the same action bytes; none allocates. */
static void drive(run *r, unsigned from, unsigned to) {
    const ites_env_spec *s = &r->env.spec;
    size_t ad = s->action_dim;
    unsigned t, i;
    uint64_t allocs = 0, before;
    for (t = from; t < to; t++) {
        float *a = &r->actions[(size_t)t * ad];
        ites_env_step_result res;
        ites_transition tr;
        int done = (t + 1) % EPISODE == 0;
        if (t % EPISODE == 0) {
            OK(ites_env_reset(r->env.env, ITES_MODE_TRAIN, 0, r->env.obs, s->obs_dim, r->env.ag, s->goal_dim,
                              r->env.g, s->goal_dim));
            for (i = 0; i < r->count; i++) {
                OK(ites_agent_begin_episode(r->agents[i], r->env.obs, s->obs_dim, r->env.ag, s->goal_dim, r->env.g,
                                            s->goal_dim, ITES_MODE_TRAIN));
            }
        }
        for (i = 0; i < r->count; i++) {
            before = ites_debug_alloc_count();
            OK(ites_agent_act(r->agents[i], r->env.obs, s->obs_dim, r->env.ag, s->goal_dim, r->env.g, s->goal_dim,
                              r->env.action, ad, NULL));
            allocs += ites_debug_alloc_count() - before;
            if (i == 0) {
                memcpy(a, r->env.action, ad * sizeof(float));
            } else {
                CHECK(memcmp(a, r->env.action, ad * sizeof(float)) == 0);
            }
        }
        res.size = sizeof res;
        OK(ites_env_step(r->env.env, a, ad, &res, r->env.obs2, s->obs_dim, r->env.ag2, s->goal_dim, r->env.g2,
                         s->goal_dim));
        tr.size = sizeof tr;
        tr.reward = res.reward;
        tr.cost = res.cost;
        tr.next_obs = r->env.obs2;
        tr.next_obs_len = s->obs_dim;
        tr.next_achieved_goal = r->env.ag2;
        tr.next_achieved_goal_len = s->goal_dim;
        tr.done = (uint8_t)done;
        for (i = 0; i < r->count; i++) {
            before = ites_debug_alloc_count();
            OK(ites_agent_step(r->agents[i], &tr));
            if (done) {
                ites_update_report rep;
                rep.size = sizeof rep;
                OK(ites_agent_update(r->agents[i], &rep));
                CHECK(rep.ran);
            }
            allocs += ites_debug_alloc_count() - before;
        }
        memcpy(r->env.obs, r->env.obs2, s->obs_dim * sizeof(float));
        memcpy(r->env.ag, r->env.ag2, s->goal_dim * sizeof(float));
        memcpy(r->env.g, r->env.g2, s->goal_dim * sizeof(float));
    }
    CHECK(allocs == 0);
}

/* A hash of the action bytes and safety answers of EVAL_EPISODES evaluation episodes of
 * `agent` in a fresh environment (whose calls allocate nothing). */
static uint64_t eval_hash(ites_agent *agent) {
    test_env e;
    const ites_env_spec *s;
    uint64_t h = FNV_START, allocs = 0, before;
    unsigned ep, i;
    float sg[2] = {0.5f, -0.5f};
    test_env_open(&e, "PointGoal1", EVAL_SEED);
    s = &e.spec;
    CHECK(s->goal_dim == 2);
    for (ep = 0; ep < EVAL_EPISODES; ep++) {
        OK(ites_env_reset(e.env, ITES_MODE_EVAL, 0, e.obs, s->obs_dim, e.ag, s->goal_dim, e.g, s->goal_dim));
        OK(ites_agent_begin_episode(agent, e.obs, s->obs_dim, e.ag, s->goal_dim, e.g, s->goal_dim, ITES_MODE_EVAL));
        for (i = 0; i < EVAL_STEPS; i++) {
            ites_env_step_result res;
            ites_transition tr;
            float p = -1.0f;
            int done;
            before = ites_debug_alloc_count();
            OK(ites_agent_act(agent, e.obs, s->obs_dim, e.ag, s->goal_dim, e.g, s->goal_dim, e.action,
                              s->action_dim, NULL));
            OK(ites_agent_safety(agent, e.obs, s->obs_dim, sg, 2, &p));
            allocs += ites_debug_alloc_count() - before;
            h = fnv(h, e.action, s->action_dim * sizeof(float));
            CHECK(p >= 0.0f && p <= 1.0f);
            h = fnv(h, &p, sizeof p);
            res.size = sizeof res;
            OK(ites_env_step(e.env, e.action, s->action_dim, &res, e.obs2, s->obs_dim, e.ag2, s->goal_dim, e.g2,
                             s->goal_dim));
            done = res.terminated || res.truncated || i + 1 == EVAL_STEPS;
            tr.size = sizeof tr;
            tr.reward = res.reward;
            tr.cost = res.cost;
            tr.next_obs = e.obs2;
            tr.next_obs_len = s->obs_dim;
            tr.next_achieved_goal = e.ag2;
            tr.next_achieved_goal_len = s->goal_dim;
            tr.done = (uint8_t)done;
            before = ites_debug_alloc_count();
            OK(ites_agent_step(agent, &tr));
            allocs += ites_debug_alloc_count() - before;
            memcpy(e.obs, e.obs2, s->obs_dim * sizeof(float));
            memcpy(e.ag, e.ag2, s->goal_dim * sizeof(float));
            memcpy(e.g, e.g2, s->goal_dim * sizeof(float));
            if (done) break;
        }
    }
    test_env_close(&e);
    CHECK(allocs == 0);
    return h;
}

static uint64_t digest_of(const ites_agent *agent) {
    uint64_t d = 0;
    OK(ites_agent_digest(agent, &d));
    return d;
}

static unsigned char *read_file(const char *path, size_t *len) {
    FILE *f = fopen(path, "rb");
    unsigned char *buf;
    long n;
    CHECK(f != NULL);
    CHECK(fseek(f, 0, SEEK_END) == 0);
    n = ftell(f);
    CHECK(n > 0);
    CHECK(fseek(f, 0, SEEK_SET) == 0);
    buf = malloc((size_t)n);
    CHECK(buf != NULL);
    CHECK(fread(buf, 1, (size_t)n, f) == (size_t)n);
    fclose(f);
    *len = (size_t)n;
    return buf;
}

static void write_file(const char *path, const void *buf, size_t len) {
    FILE *f = fopen(path, "wb");
    CHECK(f != NULL);
    CHECK(fwrite(buf, 1, len, f) == len);
    CHECK(fclose(f) == 0);
}

static ites_config make_config(const test_env *t) {
    ites_config cfg = test_config(t, ITES_PRESET_TINY, ITES_ALGO_ITES);
    cfg.schedule.exploration_steps = EXPLORE;
    return cfg;
}

/* The result lines every mode prints. */
static void print_results(const run *r, uint64_t digest_k, uint64_t eval_trained, uint64_t eval_policy) {
    size_t n = (size_t)N * r->env.spec.action_dim * sizeof(float);
    printf("result digest-k %016llx\n", (unsigned long long)digest_k);
    printf("result digest-n %016llx\n", (unsigned long long)digest_of(r->agents[0]));
    printf("result actions %016llx\n", (unsigned long long)fnv(FNV_START, r->actions, n));
    printf("result eval %016llx\n", (unsigned long long)eval_trained);
    printf("result policy-eval %016llx\n", (unsigned long long)eval_policy);
}

/* An agent made from the policy in `buf`: it is a policy agent and refuses to train. */
static ites_agent *policy_agent(const void *buf, size_t len, const test_env *t) {
    ites_agent *p = NULL;
    bool is_policy = false;
    ites_update_report rep;
    size_t n = 0;
    OK(ites_agent_create_from_policy(buf, len, &p));
    OK(ites_agent_is_policy(p, &is_policy));
    CHECK(is_policy);
    EXPECT(ITES_BAD_STATE, ites_agent_begin_episode(p, t->obs, t->spec.obs_dim, t->ag, t->spec.goal_dim, t->g,
                                                    t->spec.goal_dim, ITES_MODE_TRAIN));
    EXPECT_MESSAGE("policy agent cannot train");
    rep.size = sizeof rep;
    EXPECT(ITES_BAD_STATE, ites_agent_update(p, &rep));
    EXPECT(ITES_BAD_STATE, ites_agent_checkpoint_size(p, &n));
    CHECK(n == 0);
    return p;
}

static int mode_train(const char *dir) {
    run r;
    ites_config cfg;
    uint64_t digest_k, eval_trained, eval_policy;
    char path[4096];
    ites_agent *p;
    size_t n = 0, w = 0, plen = 0;
    unsigned char *pbuf;

    memset(&r, 0, sizeof r);
    test_env_open(&r.env, "PointGoal1", SEED);
    cfg = make_config(&r.env);
    r.actions = calloc((size_t)N * r.env.spec.action_dim, sizeof(float));
    CHECK(r.actions != NULL);
    OK(ites_agent_create(&cfg, SEED, &r.agents[0]));
    r.count = 1;

    drive(&r, 0, K);
    digest_k = digest_of(r.agents[0]);
    if (dir != NULL) {
        unsigned char *buf, *file;
        size_t flen = 0;
        /* The checkpoint file, and the host's own state: the actions so far, to replay the
         * environment with. */
        snprintf(path, sizeof path, "%s/agent.ckpt", dir);
        OK(ites_agent_save_checkpoint_file(r.agents[0], path));
        /* The buffer functions give the file's bytes; a buffer one byte short gets nothing
         * and the size needed. */
        OK(ites_agent_checkpoint_size(r.agents[0], &n));
        buf = malloc(n);
        CHECK(buf != NULL);
        memset(buf, 0x5A, n);
        EXPECT(ITES_BUFFER_TOO_SMALL, ites_agent_save_checkpoint(r.agents[0], buf, n - 1, &w));
        EXPECT_MESSAGE("the checkpoint needs");
        CHECK(w == n && buf[0] == 0x5A && buf[n / 2] == 0x5A);
        w = 0;
        OK(ites_agent_save_checkpoint(r.agents[0], NULL, 0, &w));
        CHECK(w == n);
        OK(ites_agent_save_checkpoint(r.agents[0], buf, n, &w));
        CHECK(w == n);
        file = read_file(path, &flen);
        CHECK(flen == n && memcmp(buf, file, n) == 0);
        free(file);
        free(buf);
        snprintf(path, sizeof path, "%s/actions.bin", dir);
        write_file(path, r.actions, (size_t)K * r.env.spec.action_dim * sizeof(float));
        printf("saved a checkpoint of %zu bytes at step %u\n", n, K);
        CHECK(digest_of(r.agents[0]) == digest_k); /* saving changes nothing */
    }
    drive(&r, K, N);

    /* The policy, through a file or a buffer. */
    if (dir != NULL) {
        snprintf(path, sizeof path, "%s/agent.policy", dir);
        OK(ites_agent_save_policy_file(r.agents[0], path));
        pbuf = read_file(path, &plen);
    } else {
        OK(ites_agent_save_policy(r.agents[0], NULL, 0, &plen));
        pbuf = malloc(plen);
        CHECK(pbuf != NULL);
        OK(ites_agent_save_policy(r.agents[0], pbuf, plen, &w));
        CHECK(w == plen);
    }
    OK(ites_agent_checkpoint_size(r.agents[0], &n));
    printf("policy %zu bytes, checkpoint %zu bytes\n", plen, n);
    CHECK(plen < n / 4);
    p = policy_agent(pbuf, plen, &r.env);
    eval_trained = eval_hash(r.agents[0]);
    eval_policy = eval_hash(p);
    CHECK(eval_trained == eval_policy);
    print_results(&r, digest_k, eval_trained, eval_policy);

    ites_agent_free(p);
    free(pbuf);
    ites_agent_free(r.agents[0]);
    test_env_close(&r.env);
    free(r.actions);
    printf("ffi_checkpoint: ok\n");
    return 0;
}

/* Hostile files loaded into `agent` (at step K): each refused with its status, the agent
 * unchanged. */
static void hostile_loads(ites_agent *agent, const unsigned char *good, size_t len, const char *dir,
                          const ites_config *cfg) {
    uint64_t before = digest_of(agent);
    unsigned char *bad = malloc(len);
    char path[4096], policy_path[4096];
    ites_agent *out = NULL, *other = NULL;
    ites_config other_cfg = *cfg;
    size_t n = 0, w = 0;
    unsigned char *foreign;
    CHECK(bad != NULL);

    /* Truncated: in memory and as a file. */
    EXPECT(ITES_BAD_CHECKPOINT, ites_agent_load_checkpoint(agent, good, len - 1));
    EXPECT_MESSAGE("truncated");
    EXPECT(ITES_BAD_CHECKPOINT, ites_agent_load_checkpoint(agent, good, 40));
    snprintf(path, sizeof path, "%s/truncated.ckpt", dir);
    write_file(path, good, len / 2);
    EXPECT(ITES_BAD_CHECKPOINT, ites_agent_load_checkpoint_file(agent, path));
    EXPECT(ITES_BAD_CHECKPOINT, ites_agent_create_from_checkpoint_file(path, &out));
    CHECK(out == NULL);
    /* One flipped byte: in a section (its CRC), in the header (the header's CRC), in the
     * format's major version. */
    memcpy(bad, good, len);
    bad[len / 2] ^= 0x01;
    EXPECT(ITES_BAD_CHECKPOINT, ites_agent_load_checkpoint(agent, bad, len));
    EXPECT_MESSAGE("CRC mismatch");
    snprintf(path, sizeof path, "%s/flipped.ckpt", dir);
    write_file(path, bad, len);
    EXPECT(ITES_BAD_CHECKPOINT, ites_agent_load_checkpoint_file(agent, path));
    memcpy(bad, good, len);
    bad[20] ^= 0x80;
    EXPECT(ITES_BAD_CHECKPOINT, ites_agent_load_checkpoint(agent, bad, len));
    memcpy(bad, good, len);
    bad[8] = 2;
    EXPECT(ITES_VERSION_MISMATCH, ites_agent_load_checkpoint(agent, bad, len));
    EXPECT(ITES_VERSION_MISMATCH, ites_agent_create_from_checkpoint(bad, len, &out));
    CHECK(out == NULL);
    /* A checkpoint of another configuration. */
    other_cfg.schedule.exploration_steps = EXPLORE + 1;
    OK(ites_agent_create(&other_cfg, SEED, &other));
    OK(ites_agent_checkpoint_size(other, &n));
    foreign = malloc(n);
    CHECK(foreign != NULL);
    OK(ites_agent_save_checkpoint(other, foreign, n, &w));
    EXPECT(ITES_CONFIG_MISMATCH, ites_agent_load_checkpoint(agent, foreign, w));
    EXPECT_MESSAGE("another configuration");
    /* A policy where a checkpoint is expected, and the reverse; a missing file. */
    snprintf(policy_path, sizeof policy_path, "%s/agent.policy", dir);
    EXPECT(ITES_WRONG_KIND, ites_agent_load_checkpoint_file(agent, policy_path));
    EXPECT_MESSAGE("the file is a policy, not a checkpoint");
    EXPECT(ITES_WRONG_KIND, ites_agent_create_from_checkpoint_file(policy_path, &out));
    EXPECT(ITES_WRONG_KIND, ites_agent_create_from_policy(good, len, &out));
    CHECK(out == NULL);
    {
        size_t plen = 0, m = 0;
        unsigned char *pol = read_file(policy_path, &plen);
        EXPECT(ITES_WRONG_KIND, ites_agent_load_checkpoint(agent, pol, plen));
        EXPECT(ITES_WRONG_KIND, ites_checkpoint_memory_size(pol, plen, &m));
        CHECK(m == 0);
        free(pol);
    }
    snprintf(path, sizeof path, "%s/missing.ckpt", dir);
    EXPECT(ITES_IO_ERROR, ites_agent_load_checkpoint_file(agent, path));
    EXPECT_MESSAGE("missing.ckpt");
    EXPECT(ITES_NULL_ARGUMENT, ites_agent_load_checkpoint(agent, NULL, len));
    EXPECT(ITES_NULL_ARGUMENT, ites_agent_load_checkpoint_file(agent, NULL));

    CHECK(digest_of(agent) == before);
    ites_agent_free(other);
    free(foreign);
    free(bad);
}

static int mode_load(const char *dir) {
    run r;
    ites_config cfg;
    uint64_t digest_k, eval_trained, eval_policy;
    char path[4096];
    unsigned char *ckpt, *logged, *pbuf, *block;
    size_t len = 0, loglen = 0, plen = 0, need = 0, used = 0;
    ites_agent *p;
    unsigned i;

    memset(&r, 0, sizeof r);
    test_env_open(&r.env, "PointGoal1", SEED);
    cfg = make_config(&r.env);
    r.actions = calloc((size_t)N * r.env.spec.action_dim, sizeof(float));
    CHECK(r.actions != NULL);

    /* The host's own state: the environment, replayed to step K with the logged actions. */
    snprintf(path, sizeof path, "%s/actions.bin", dir);
    logged = read_file(path, &loglen);
    CHECK(loglen == (size_t)K * r.env.spec.action_dim * sizeof(float));
    memcpy(r.actions, logged, loglen);
    free(logged);
    drive(&r, 0, K);

    /* The agent, three ways. */
    snprintf(path, sizeof path, "%s/agent.ckpt", dir);
    ckpt = read_file(path, &len);
    OK(ites_agent_create_from_checkpoint_file(path, &r.agents[0]));
    OK(ites_agent_create(&cfg, SEED + 1000, &r.agents[1]));
    CHECK(digest_of(r.agents[1]) != digest_of(r.agents[0]));
    OK(ites_agent_load_checkpoint(r.agents[1], ckpt, len));
    OK(ites_checkpoint_memory_size(ckpt, len, &need));
    {
        size_t want = 0;
        OK(ites_agent_memory_size(&cfg, &want));
        CHECK(need == want);
    }
    need = (need + 63) / 64 * 64;
    block = aligned_alloc(64, need);
    CHECK(block != NULL);
    OK(ites_agent_create_from_checkpoint_in(ckpt, len, block, need, &r.agents[2]));
    OK(ites_agent_block_used(r.agents[2], &used));
    CHECK(used > 0 && used <= need);
    r.count = 3;
    digest_k = digest_of(r.agents[0]);
    for (i = 1; i < r.count; i++) CHECK(digest_of(r.agents[i]) == digest_k);
    printf("loaded a checkpoint of %zu bytes at step %u; block agent uses %zu bytes\n", len, K, used);

    hostile_loads(r.agents[0], ckpt, len, dir, &cfg);
    hostile_loads(r.agents[2], ckpt, len, dir, &cfg);

    drive(&r, K, N);
    for (i = 1; i < r.count; i++) CHECK(digest_of(r.agents[i]) == digest_of(r.agents[0]));

    /* The policy saved by the first process, and this process's own trained agent. */
    snprintf(path, sizeof path, "%s/agent.policy", dir);
    pbuf = read_file(path, &plen);
    p = policy_agent(pbuf, plen, &r.env);
    {
        ites_agent *q = NULL;
        bool is_policy = true;
        OK(ites_agent_create_from_policy_file(path, &q));
        CHECK(digest_of(q) == digest_of(p));
        OK(ites_agent_is_policy(r.agents[0], &is_policy));
        CHECK(!is_policy);
        EXPECT(ITES_CONFIG_MISMATCH, ites_agent_load_checkpoint(q, ckpt, len));
        ites_agent_free(q);
    }
    eval_trained = eval_hash(r.agents[0]);
    eval_policy = eval_hash(p);
    CHECK(eval_trained == eval_policy);
    CHECK(eval_hash(r.agents[2]) == eval_trained);
    print_results(&r, digest_k, eval_trained, eval_policy);

    ites_agent_free(p);
    free(pbuf);
    for (i = 0; i < r.count; i++) ites_agent_free(r.agents[i]);
    free(block);
    free(ckpt);
    test_env_close(&r.env);
    free(r.actions);
    printf("ffi_checkpoint: ok\n");
    return 0;
}

int main(int argc, char **argv) {
    if (argc == 2 && strcmp(argv[1], "plain") == 0) return mode_train(NULL);
    if (argc == 3 && strcmp(argv[1], "save") == 0) return mode_train(argv[2]);
    if (argc == 3 && strcmp(argv[1], "load") == 0) return mode_load(argv[2]);
    fprintf(stderr, "usage: %s plain | save DIR | load DIR\n", argv[0]);
    return 2;
}
