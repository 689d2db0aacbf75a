/* Recording a C host's run through the C ABI (ites_agent_recorder_*), two modes:
 *
 *   ffi_record record DIR   trains agents in lockstep on the built-in HazardReach, with the
 *                           same inputs: A (heap) records into DIR/run.mcap and is closed;
 *                           D (in a caller block) records into DIR/block.mcap with the same
 *                           calls and is freed with its recorder open; B records nothing; X
 *                           was refused a recorder (an unwritable path, /dev/full) first.
 *                           Training episodes (one with a sliced update), an evaluation
 *                           episode, episodes ended with the host's success and episodes
 *                           ended by the next begin_episode or the close, with the host in
 *                           round-upward mode. Every agent must choose the same action
 *                           bytes and end with the same digest, and act, step and update
 *                           must allocate nothing while recording. Then B records two
 *                           more episodes into DIR/later.mcap (from its checkpoint, which
 *                           the file embeds). Hostile recorder calls get their statuses.
 *   ffi_record full DIR     the same run with a file-size limit (RLIMIT_FSIZE): the recording
 *                           into DIR/full.mcap fails part-way, which the recorder reports as
 *                           ITES_IO_ERROR while the agent trains on exactly as its twin.
 *
 * Each mode prints "result" lines; the harness (ffi/tests/c_programs.rs) replays the files
 * with ites-record (what `ites replay` runs) and checks that they are identical to these
 * numbers, that DIR/run.mcap and DIR/block.mcap are the same bytes, and that DIR/full.mcap
 * replays up to its last complete episode. */
#define _XOPEN_SOURCE 700
#include <fenv.h>
#include <signal.h>
#include <sys/resource.h>

#include "ffi_common.h"

#define SEED 41
#define EPISODES 6
#define EVAL_AFTER 2  /* an evaluation episode after this training episode */
#define SLICED 3      /* this training episode's update runs in slices */
#define SLICE_UNITS 8
#define EVAL_STEPS 40
#define MAX_AGENTS 4
#define FILE_LIMIT 60000 /* bytes, in mode `full`: a few episodes' worth */

static uint64_t fnv(uint64_t h, const void *p, size_t n) {
    const unsigned char *b = p;
    size_t i;
    for (i = 0; i < n; i++) {
        h ^= b[i];
        h *= 0x100000001b3ULL;
    }
    return h;
}

typedef struct {
    test_env env;
    ites_agent *agents[MAX_AGENTS]; /* driven in lockstep with the same inputs */
    int records[MAX_AGENTS];        /* this agent has a recorder open */
    unsigned count;
    uint64_t actions;               /* hash of every action byte */
    unsigned long long allocs;      /* allocations inside act, step and update */
    unsigned steps, updates, episodes;
} run;

/* One episode of every agent; returns whether the goal was met. */
static int episode(run *r, uint32_t mode, unsigned max_steps) {
    const ites_env_spec *s = &r->env.spec;
    size_t ad = s->action_dim;
    unsigned t, i;
    int met = 0;
    float *first = calloc(ad, sizeof(float));
    CHECK(first != NULL);
    OK(ites_env_reset(r->env.env, mode, 0, r->env.obs, s->obs_dim, r->env.ag, s->goal_dim, r->env.g, s->goal_dim));
    for (i = 0; i < r->count; i++) {
        /* The recorder writes the previous episode here (not counted: it may allocate). */
        OK(ites_agent_begin_episode(r->agents[i], r->env.obs, s->obs_dim, r->env.ag, s->goal_dim, r->env.g,
                                    s->goal_dim, mode));
    }
    for (t = 0; t < max_steps; t++) {
        ites_env_step_result res;
        ites_transition tr;
        uint64_t before;
        int done;
        for (i = 0; i < r->count; i++) {
            before = ites_debug_alloc_count();
            OK(ites_agent_act(r->agents[i], r->env.obs, s->obs_dim, r->env.ag, s->goal_dim, r->env.g, s->goal_dim,
                              r->env.action, ad, NULL));
            r->allocs += ites_debug_alloc_count() - before;
            if (i == 0) {
                memcpy(first, r->env.action, ad * sizeof(float));
            } else {
                CHECK(memcmp(first, r->env.action, ad * sizeof(float)) == 0);
            }
        }
        r->actions = fnv(r->actions, first, ad * sizeof(float));
        res.size = sizeof res;
        OK(ites_env_step(r->env.env, first, ad, &res, r->env.obs2, s->obs_dim, r->env.ag2, s->goal_dim, r->env.g2,
                         s->goal_dim));
        met |= res.goal_met;
        done = res.terminated || res.truncated || t + 1 == max_steps;
        tr.size = sizeof tr;
        /* One tiny reward per episode makes the episode's f64 sum of rewards inexact, so that
         * the host's rounding mode would show in it if the recorder summed in that mode. */
        tr.reward = t == 1 ? 1e-20f : res.reward;
        tr.cost = res.cost;
        tr.next_obs = r->env.obs2;
        tr.next_obs_len = s->obs_dim;
        tr.next_achieved_goal = r->env.ag2;
        tr.next_achieved_goal_len = s->goal_dim;
        tr.done = (uint8_t)done;
        for (i = 0; i < r->count; i++) {
            before = ites_debug_alloc_count();
            OK(ites_agent_step(r->agents[i], &tr));
            r->allocs += ites_debug_alloc_count() - before;
        }
        r->steps++;
        memcpy(r->env.obs, r->env.obs2, s->obs_dim * sizeof(float));
        memcpy(r->env.ag, r->env.ag2, s->goal_dim * sizeof(float));
        memcpy(r->env.g, r->env.g2, s->goal_dim * sizeof(float));
        if (done) break;
    }
    r->episodes++;
    free(first);
    return met;
}

/* The episode-end update of every agent, whole (slice 0) or in slices; all report alike. */
static void update(run *r, uint64_t slice) {
    unsigned i, calls = 0;
    for (i = 0; i < r->count; i++) {
        ites_update_report rep;
        unsigned n = 0;
        rep.size = sizeof rep;
        do {
            uint64_t before = ites_debug_alloc_count();
            if (slice == 0) {
                OK(ites_agent_update(r->agents[i], &rep));
            } else {
                OK(ites_agent_update_slice(r->agents[i], slice, &rep));
            }
            r->allocs += ites_debug_alloc_count() - before;
            n++;
        } while (!rep.finished);
        CHECK(rep.ran || n > 1);
        CHECK(i == 0 || n == calls);
        calls = n;
    }
    r->updates += calls;
}

static uint64_t digest_of(const ites_agent *agent) {
    uint64_t d = 0;
    OK(ites_agent_digest(agent, &d));
    return d;
}

static ites_config make_config(const test_env *t) {
    ites_config cfg = test_config(t, ITES_PRESET_TINY, ITES_ALGO_ITES);
    cfg.schedule.exploration_steps = t->spec.max_episode_steps; /* the first episode is the warm-up */
    return cfg;
}

static void join(const char *dir, const char *name, char *out, size_t len) {
    int n = snprintf(out, len, "%s/%s", dir, name);
    CHECK(n > 0 && (size_t)n < len);
}

/* Every agent of `r` trains EPISODES episodes; the recording ones end each even episode
 * themselves (with the success of the host), the others are ended by the next
 * begin_episode or by the close. `end_status` receives, per episode, the status of the
 * first recording agent's end_episode (ITES_OK for the episodes ended automatically). */
static void train(run *r, ites_status *end_status) {
    unsigned ep, i;
    for (ep = 0; ep < EPISODES; ep++) {
        int met = episode(r, ITES_MODE_TRAIN, r->env.spec.max_episode_steps);
        int first = 1;
        update(r, ep == SLICED ? SLICE_UNITS : 0);
        end_status[ep] = ITES_OK;
        if (ep % 2 == 0 && ep + 1 < EPISODES) {
            for (i = 0; i < r->count; i++) {
                if (!r->records[i]) continue;
                {
                    ites_status s = ites_agent_recorder_end_episode(r->agents[i], met != 0);
                    if (first) end_status[ep] = s;
                    first = 0;
                }
            }
        }
        if (ep == EVAL_AFTER) {
            episode(r, ITES_MODE_EVAL, EVAL_STEPS);
        }
    }
}

static void print_results(const run *r) {
    printf("result steps %u\n", r->steps);
    printf("result updates %u\n", r->updates);
    printf("result episodes %u\n", r->episodes);
    printf("result digest %016llx\n", (unsigned long long)digest_of(r->agents[0]));
    printf("result actions %016llx\n", (unsigned long long)r->actions);
}

/* The environment's version in the recording: the built-in one, created by this host. */
static const char *env_version(char *buf, size_t len) {
    int n = snprintf(buf, len, "ites_env_create seed %d, libites %s", SEED, ites_version());
    CHECK(n > 0 && (size_t)n < len);
    return buf;
}

/* Statuses of bad recorder calls on a new agent, which stays new. */
static void hostile(ites_agent *x, const char *dir, const char *ver) {
    char path[4096], missing[4096];
    FILE *full;
    join(dir, "run-hostile.mcap", path, sizeof path);
    join(dir, "missing-folder/run.mcap", missing, sizeof missing);
    EXPECT(ITES_NULL_ARGUMENT, ites_agent_recorder_open(NULL, path, "HazardReach", ver));
    EXPECT(ITES_NULL_ARGUMENT, ites_agent_recorder_open(x, NULL, "HazardReach", ver));
    EXPECT_MESSAGE("path");
    EXPECT(ITES_NULL_ARGUMENT, ites_agent_recorder_open(x, path, NULL, ver));
    EXPECT_MESSAGE("env_name");
    EXPECT(ITES_NULL_ARGUMENT, ites_agent_recorder_open(x, path, "HazardReach", NULL));
    EXPECT_MESSAGE("env_version");
    EXPECT(ITES_INVALID_ARGUMENT, ites_agent_recorder_open(x, path, "Hazard\xff\xfeReach", ver));
    EXPECT_MESSAGE("env_name is not UTF-8");
    EXPECT(ITES_INVALID_ARGUMENT, ites_agent_recorder_open(x, path, "HazardReach", "\xc3("));
    EXPECT_MESSAGE("env_version is not UTF-8");
    /* An unwritable path: nothing opens, the agent is as it was. */
    EXPECT(ITES_IO_ERROR, ites_agent_recorder_open(x, missing, "HazardReach", ver));
    EXPECT_MESSAGE("missing-folder");
    /* A full disk at the start: /dev/full takes the file and refuses every byte. */
    full = fopen("/dev/full", "wb");
    if (full != NULL) {
        fclose(full);
        EXPECT(ITES_IO_ERROR, ites_agent_recorder_open(x, "/dev/full", "HazardReach", ver));
        EXPECT_MESSAGE("/dev/full");
    }
    /* No recorder is open. */
    EXPECT(ITES_BAD_STATE, ites_agent_recorder_status(x));
    EXPECT(ITES_BAD_STATE, ites_agent_recorder_end_episode(x, true));
    EXPECT(ITES_BAD_STATE, ites_agent_recorder_close(x));
    EXPECT_MESSAGE("no recorder");
    EXPECT(ITES_NULL_ARGUMENT, ites_agent_recorder_status(NULL));
    EXPECT(ITES_NULL_ARGUMENT, ites_agent_recorder_end_episode(NULL, false));
    EXPECT(ITES_NULL_ARGUMENT, ites_agent_recorder_close(NULL));
    /* A policy agent cannot be recorded: replay would start from a checkpoint. */
    {
        size_t n = 0, w = 0;
        unsigned char *buf;
        ites_agent *y = NULL;
        OK(ites_agent_save_policy(x, NULL, 0, &n));
        buf = malloc(n);
        CHECK(buf != NULL);
        OK(ites_agent_save_policy(x, buf, n, &w));
        OK(ites_agent_create_from_policy(buf, w, &y));
        EXPECT(ITES_BAD_STATE, ites_agent_recorder_open(y, path, "HazardReach", ver));
        EXPECT_MESSAGE("policy");
        ites_agent_free(y);
        free(buf);
    }
}

static int mode_record(const char *dir) {
    run r;
    ites_config cfg;
    ites_agent *a = NULL, *b = NULL, *x = NULL, *d = NULL;
    void *block;
    size_t block_len = 0;
    char run_path[4096], block_path[4096], later_path[4096], ver[64];
    ites_status ends[EPISODES];
    unsigned i;
    uint64_t dg;

    memset(&r, 0, sizeof r);
    r.actions = 0xcbf29ce484222325ULL;
    test_env_open(&r.env, "HazardReach", SEED);
    cfg = make_config(&r.env);
    env_version(ver, sizeof ver);
    join(dir, "run.mcap", run_path, sizeof run_path);
    join(dir, "block.mcap", block_path, sizeof block_path);
    join(dir, "later.mcap", later_path, sizeof later_path);

    OK(ites_agent_create(&cfg, SEED, &x));
    hostile(x, dir, ver);

    OK(ites_agent_create(&cfg, SEED, &a));
    OK(ites_agent_recorder_open(a, run_path, "HazardReach", ver));
    OK(ites_agent_recorder_status(a));
    EXPECT(ITES_BAD_STATE, ites_agent_recorder_open(a, run_path, "HazardReach", ver));
    EXPECT_MESSAGE("already open");
    EXPECT(ITES_BAD_STATE, ites_agent_recorder_end_episode(a, false)); /* no episode yet */
    {
        /* A checkpoint cannot be loaded while recording (replay could not follow). */
        size_t n = 0, w = 0;
        unsigned char *buf;
        OK(ites_agent_checkpoint_size(x, &n));
        buf = malloc(n);
        CHECK(buf != NULL);
        OK(ites_agent_save_checkpoint(x, buf, n, &w));
        EXPECT(ITES_BAD_STATE, ites_agent_load_checkpoint(a, buf, w));
        EXPECT_MESSAGE("recorder");
        free(buf);
    }
    OK(ites_agent_create(&cfg, SEED, &b));
    OK(ites_agent_memory_size(&cfg, &block_len));
    block = malloc(block_len);
    CHECK(block != NULL);
    OK(ites_agent_create_in(&cfg, SEED, block, block_len, &d));
    OK(ites_agent_recorder_open(d, block_path, "HazardReach", ver));

    r.agents[0] = a;
    r.records[0] = 1;
    r.agents[1] = b;
    r.agents[2] = x;
    r.agents[3] = d;
    r.records[3] = 1;
    r.count = 4;
    /* The host rounds upward: the agent computes as always, and so does the recorder (the
     * episodes' sums of rewards and costs come out as replay computes them). */
    CHECK(fesetround(FE_UPWARD) == 0);
    train(&r, ends);
    CHECK(fegetround() == FE_UPWARD);
    CHECK(fesetround(FE_TONEAREST) == 0);
    for (i = 0; i < EPISODES; i++) CHECK(ends[i] == ITES_OK);
    CHECK(r.allocs == 0);

    dg = digest_of(a);
    for (i = 1; i < r.count; i++) CHECK(digest_of(r.agents[i]) == dg);
    print_results(&r);

    OK(ites_agent_recorder_status(a));
    OK(ites_agent_recorder_close(a));
    EXPECT(ITES_BAD_STATE, ites_agent_recorder_close(a));
    EXPECT(ITES_BAD_STATE, ites_agent_recorder_status(a));
    CHECK(digest_of(a) == dg);
    /* D's recording is finished by the free. */
    ites_agent_free(d);
    free(block);

    /* An agent that has run records from its checkpoint, embedded in the file: B goes on
     * recording into DIR/later.mcap, X beside it without. */
    {
        run r2;
        unsigned ep;
        memset(&r2, 0, sizeof r2);
        r2.actions = 0xcbf29ce484222325ULL;
        r2.env = r.env;
        r2.agents[0] = b;
        r2.records[0] = 1;
        r2.agents[1] = x;
        r2.count = 2;
        OK(ites_agent_recorder_open(b, later_path, "HazardReach", ver));
        for (ep = 0; ep < 2; ep++) {
            episode(&r2, ITES_MODE_TRAIN, r2.env.spec.max_episode_steps);
            update(&r2, 0);
        }
        OK(ites_agent_recorder_close(b));
        CHECK(r2.allocs == 0);
        CHECK(digest_of(b) == digest_of(x));
        printf("result later-steps %u\n", r2.steps);
        printf("result later-digest %016llx\n", (unsigned long long)digest_of(b));
    }
    ites_agent_free(a);
    ites_agent_free(b);
    ites_agent_free(x);
    test_env_close(&r.env);
    printf("ffi_record: ok\n");
    return 0;
}

static int mode_full(const char *dir) {
    run r;
    ites_config cfg;
    ites_agent *a = NULL, *b = NULL;
    char path[4096], ver[64];
    ites_status ends[EPISODES];
    struct rlimit lim;
    unsigned ep, first_failed;

    memset(&r, 0, sizeof r);
    r.actions = 0xcbf29ce484222325ULL;
    test_env_open(&r.env, "HazardReach", SEED);
    cfg = make_config(&r.env);
    env_version(ver, sizeof ver);
    join(dir, "full.mcap", path, sizeof path);

    /* A write past the limit fails with EFBIG instead of raising SIGXFSZ. */
    CHECK(signal(SIGXFSZ, SIG_IGN) != SIG_ERR);
    lim.rlim_cur = lim.rlim_max = FILE_LIMIT;
    CHECK(setrlimit(RLIMIT_FSIZE, &lim) == 0);

    OK(ites_agent_create(&cfg, SEED, &a));
    OK(ites_agent_create(&cfg, SEED, &b));
    OK(ites_agent_recorder_open(a, path, "HazardReach", ver));
    r.agents[0] = a;
    r.records[0] = 1;
    r.agents[1] = b;
    r.count = 2;
    train(&r, ends);
    /* Episodes 0, 2 and 4 were ended by the host: the file fills up during the run, and
     * every end after the failure reports it. */
    for (ep = 0; ep < EPISODES && ends[ep] == ITES_OK; ep++) {
    }
    CHECK(ep > 0 && ep < EPISODES);
    first_failed = ep;
    for (; ep < EPISODES; ep++) CHECK(ends[ep] == ITES_IO_ERROR || !(ep % 2 == 0 && ep + 1 < EPISODES));
    EXPECT(ITES_IO_ERROR, ites_agent_recorder_status(a));
    EXPECT_MESSAGE("full.mcap");
    CHECK(r.allocs == 0);
    CHECK(digest_of(a) == digest_of(b));
    print_results(&r);
    printf("result first-failed-end %u\n", first_failed);
    EXPECT(ITES_IO_ERROR, ites_agent_recorder_close(a));
    EXPECT(ITES_BAD_STATE, ites_agent_recorder_status(a));
    ites_agent_free(a);
    ites_agent_free(b);
    test_env_close(&r.env);
    printf("ffi_record: ok\n");
    return 0;
}

int main(int argc, char **argv) {
    if (argc == 3 && strcmp(argv[1], "record") == 0) return mode_record(argv[2]);
    if (argc == 3 && strcmp(argv[1], "full") == 0) return mode_full(argv[2]);
    fprintf(stderr, "usage: ffi_record record|full DIR\n");
    return 2;
}
