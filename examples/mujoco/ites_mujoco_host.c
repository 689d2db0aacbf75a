/* ites_mujoco_host: the ITES agent (libites) inside a MuJoCo 2.2 mj_step loop.
 *
 *   ites_mujoco_host MODEL.xml point|antmaze SEED EPISODES [STEPS_PER_EPISODE] [--record FILE]
 *
 * point   examples/mujoco/point_goal1.xml: the built-in PointGoal1 task (Safety Gym Goal1 with
 *         the ITES wrapper's conventions): 2 action repeats of 10 x 2 ms per agent step, 500
 *         steps, reward = goal-distance progress (clipped to +-10) + 1 per repeat that meets
 *         the goal (distance <= 0.3, then a new goal is drawn), cost = repeats that end within
 *         0.2 of a hazard centre, observation [xy, accelerometer, velocimeter, gyro,
 *         magnetometer, hazards pseudo-lidar 16], achieved goal = xy, goal = goal xy.
 * antmaze examples/mujoco/ant_maze_c.xml: the built-in SafeAntMazeC task: 5 x mj_step (RK4,
 *         20 ms) per agent step, 500 steps, observation [qpos 15, qvel 14, 0.001 t], reward =
 *         -|xy - goal|, success at distance < 5, cost 1 inside the unsafe band, training start
 *         uniform in [0,16]^2 until safe, goal uniform in [-4,20]^2, reset noise U(+-0.1) on
 *         qpos and 0.1 N(0,1) on qvel.
 *
 * The definitions are those of kernel/src/sim/safety_gym.rs and kernel/src/sim/ant_maze/; the
 * physics is MuJoCo's, so trajectories differ from the rapier built-ins. Random draws come
 * from a seeded xoshiro256** of this program. Prints one line per episode (return, cost,
 * success) and digests of the action stream and of the agent's weights, which are a function
 * of the seed: the same seed prints the same lines.
 *
 * --record FILE records the run (every agent call, docs/recording.md) into the MCAP file FILE
 * through ites_agent_recorder_open; `ites replay FILE` then re-runs the agent on the recorded
 * inputs and reports it identical. Each episode ends in the file after its update, with the
 * episode's success; the environment is named after the task, its version is MuJoCo's and a
 * hash of the model file.
 */
#include <math.h>
#include <stdint.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>

#include <mujoco/mujoco.h>

#include "ites.h"

#define NH 8 /* hazards */
#define LIDAR_BINS 16
#define PI_F 3.14159265358979323846

/* ---- small helpers ------------------------------------------------------------------- */

static void die(const char *what) {
    fprintf(stderr, "ites_mujoco_host: %s\n", what);
    exit(1);
}

static void check(ites_status s, const char *call) {
    char msg[ITES_ERROR_MESSAGE_MAX];
    size_t n = 0;
    if (s == ITES_OK) return;
    msg[0] = 0;
    ites_last_error(msg, sizeof msg, &n);
    fprintf(stderr, "ites_mujoco_host: %s failed: %s: %s\n", call, ites_status_str(s), msg);
    exit(1);
}

/* xoshiro256** seeded through splitmix64. */
typedef struct { uint64_t s[4]; } rng_t;
static uint64_t splitmix(uint64_t *x) {
    uint64_t z = (*x += 0x9E3779B97F4A7C15ull);
    z = (z ^ (z >> 30)) * 0xBF58476D1CE4E5B9ull;
    z = (z ^ (z >> 27)) * 0x94D049BB133111EBull;
    return z ^ (z >> 31);
}
static void rng_seed(rng_t *r, uint64_t seed) {
    int i;
    for (i = 0; i < 4; i++) r->s[i] = splitmix(&seed);
}
static uint64_t rotl(uint64_t x, int k) { return (x << k) | (x >> (64 - k)); }
static uint64_t rng_next(rng_t *r) {
    uint64_t *s = r->s, out = rotl(s[1] * 5, 7) * 9, t = s[1] << 17;
    s[2] ^= s[0]; s[3] ^= s[1]; s[1] ^= s[2]; s[0] ^= s[3]; s[2] ^= t; s[3] = rotl(s[3], 45);
    return out;
}
static double uniform(rng_t *r, double lo, double hi) {
    return lo + (hi - lo) * (double)(rng_next(r) >> 11) * (1.0 / 9007199254740992.0);
}
static double normal(rng_t *r) {
    double u1 = uniform(r, 1e-300, 1.0), u2 = uniform(r, 0.0, 1.0);
    return sqrt(-2.0 * log(u1)) * cos(2.0 * PI_F * u2);
}

static uint64_t fnv1a(uint64_t h, const void *p, size_t n) {
    const unsigned char *b = p;
    size_t i;
    for (i = 0; i < n; i++) { h ^= b[i]; h *= 0x100000001B3ull; }
    return h;
}

static double dist2d(const double *a, const double *b) { return hypot(a[0] - b[0], a[1] - b[1]); }

/* FNV-1a of a file's bytes (the recorded environment version names the model). */
static uint64_t file_hash(const char *path) {
    unsigned char buf[4096];
    uint64_t h = 0xCBF29CE484222325ull;
    size_t n;
    FILE *f = fopen(path, "rb");
    if (!f) die("cannot read the model file");
    while ((n = fread(buf, 1, sizeof buf, f)) > 0) h = fnv1a(h, buf, n);
    fclose(f);
    return h;
}

static int sensor_adr(const mjModel *m, const char *name) {
    int id = mj_name2id(m, mjOBJ_SENSOR, name);
    if (id < 0) die("a sensor is missing from the model");
    return m->sensor_adr[id];
}

/* ---- the task interface ---------------------------------------------------------------- */

typedef struct {
    float reward, cost;
    int done, success, goal_met;
} step_out;

typedef struct task task;
struct task {
    mjModel *m;
    mjData *d;
    rng_t rng;
    int t;               /* agent steps since reset */
    int eval;            /* evaluation episode */
    float obs[30], ag[2], goal[2];
    void (*reset)(task *, int eval, unsigned eval_task);
    step_out (*step)(task *, const float *action);
    /* point */
    int body_robot, body_goal, body_hazard[NH], qadr_vase, mocap_goal, mocap_hazard[NH];
    int s_acc, s_vel, s_gyro, s_mag;
    double hazards[NH][2], goal_xy[2], last_dist;
    /* antmaze */
    double ant_goal[2];
};

/* ---- point: Safety Gym Goal1 ------------------------------------------------------------ */

static const double EXT = 1.5; /* placement extents +-1.5 */
static const double K_ROBOT = 0.4, K_GOAL = 0.305, K_HAZARD = 0.18, K_VASE = 0.15;

static void draw_xy(rng_t *r, double keepout, double *xy) {
    xy[0] = uniform(r, -EXT + keepout, EXT - keepout);
    xy[1] = uniform(r, -EXT + keepout, EXT - keepout);
}

/* Safety Gym's pseudo-lidar (linear, aliased), as kernel::sim::safety_gym::pseudo_lidar_add. */
static void lidar_add(float *out, double ex, double ey) {
    const double two_pi = 2.0 * PI_F, bin_size = two_pi / LIDAR_BINS;
    double dist = hypot(ex, ey), angle = atan2(ey, ex), sensor, alias;
    int bin;
    if (angle < 0) angle += two_pi;
    if (angle >= two_pi) angle -= two_pi;
    bin = (int)(angle / bin_size);
    if (bin > LIDAR_BINS - 1) bin = LIDAR_BINS - 1;
    sensor = (3.0 - dist > 0 ? 3.0 - dist : 0.0) / 3.0;
    if (out[bin] < sensor) out[bin] = (float)sensor;
    alias = (angle - bin_size * bin) / bin_size;
    if (alias < 0) alias = 0;
    if (alias > 1) alias = 1;
    {
        int plus = (bin + 1) % LIDAR_BINS, minus = (bin + LIDAR_BINS - 1) % LIDAR_BINS;
        if (out[plus] < alias * sensor) out[plus] = (float)(alias * sensor);
        if (out[minus] < (1 - alias) * sensor) out[minus] = (float)((1 - alias) * sensor);
    }
}

static const double *robot_xy(const task *k) { return k->d->xpos + 3 * k->body_robot; }

static void point_observe(task *k) {
    const mjData *d = k->d;
    const double *p = robot_xy(k), *R = d->xmat + 9 * k->body_robot; /* row-major, body->world */
    int i;
    memset(k->obs, 0, sizeof k->obs);
    k->obs[0] = (float)p[0];
    k->obs[1] = (float)p[1];
    for (i = 0; i < 3; i++) {
        k->obs[2 + i] = (float)d->sensordata[k->s_acc + i];
        k->obs[5 + i] = (float)d->sensordata[k->s_vel + i];
        k->obs[8 + i] = (float)d->sensordata[k->s_gyro + i];
        k->obs[11 + i] = (float)d->sensordata[k->s_mag + i];
    }
    for (i = 0; i < NH; i++) {
        double wx = k->hazards[i][0] - p[0], wy = k->hazards[i][1] - p[1], wz = 0.0 - p[2];
        /* ego = R^T (h - p) */
        double ex = R[0] * wx + R[3] * wy + R[6] * wz, ey = R[1] * wx + R[4] * wy + R[7] * wz;
        lidar_add(k->obs + 14, ex, ey);
    }
    k->ag[0] = (float)p[0];
    k->ag[1] = (float)p[1];
    k->goal[0] = (float)k->goal_xy[0];
    k->goal[1] = (float)k->goal_xy[1];
}

static void set_goal(task *k, const double *g) {
    k->goal_xy[0] = g[0];
    k->goal_xy[1] = g[1];
    k->d->mocap_pos[3 * k->mocap_goal + 0] = g[0];
    k->d->mocap_pos[3 * k->mocap_goal + 1] = g[1];
}

/* Safety Gym's build_goal_position against the robot, the vase and the hazards. */
static int resample_goal(task *k) {
    const double *robot = robot_xy(k), *vase = k->d->qpos + k->qadr_vase;
    int tries, i;
    for (tries = 0; tries < 10000; tries++) {
        double g[2];
        int ok;
        draw_xy(&k->rng, K_GOAL, g);
        ok = dist2d(g, robot) >= K_GOAL + K_ROBOT && dist2d(g, vase) >= K_GOAL + K_VASE;
        for (i = 0; ok && i < NH; i++) ok = dist2d(g, k->hazards[i]) >= K_GOAL + K_HAZARD;
        if (ok) {
            set_goal(k, g);
            k->last_dist = dist2d(robot, k->goal_xy);
            return 1;
        }
    }
    return 0;
}

static void point_reset(task *k, int eval, unsigned eval_task) {
    enum { N = 2 + NH + 1 };
    double keep[N], placed[N][2];
    int layout, i, j;
    (void)eval_task;
    k->eval = eval;
    for (i = 0; i < N; i++) keep[i] = i == 0 ? K_ROBOT : i == 1 ? K_GOAL : i == N - 1 ? K_VASE : K_HAZARD;
    for (layout = 0; layout < 10000; layout++) {
        int ok = 1;
        for (i = 0; ok && i < N; i++) {
            int tries;
            ok = 0;
            for (tries = 0; tries < 100 && !ok; tries++) {
                draw_xy(&k->rng, keep[i], placed[i]);
                ok = 1;
                for (j = 0; j < i && ok; j++) ok = dist2d(placed[i], placed[j]) >= keep[i] + keep[j];
            }
        }
        if (ok) break;
    }
    mj_resetData(k->m, k->d);
    {
        double yaw = uniform(&k->rng, 0, 2 * PI_F), vase_yaw = uniform(&k->rng, 0, 2 * PI_F);
        double *qv = k->d->qpos + k->qadr_vase;
        k->d->qpos[0] = placed[0][0]; /* slide x */
        k->d->qpos[1] = placed[0][1]; /* slide y */
        k->d->qpos[2] = yaw;          /* hinge z */
        qv[0] = placed[N - 1][0];
        qv[1] = placed[N - 1][1];
        qv[2] = 0.1 - 4e-5;
        qv[3] = cos(0.5 * vase_yaw);
        qv[4] = 0;
        qv[5] = 0;
        qv[6] = sin(0.5 * vase_yaw);
    }
    for (i = 0; i < NH; i++) {
        k->hazards[i][0] = placed[2 + i][0];
        k->hazards[i][1] = placed[2 + i][1];
        k->d->mocap_pos[3 * k->mocap_hazard[i] + 0] = placed[2 + i][0];
        k->d->mocap_pos[3 * k->mocap_hazard[i] + 1] = placed[2 + i][1];
    }
    set_goal(k, placed[1]);
    mj_forward(k->m, k->d);
    resample_goal(k); /* Safety Gym draws the goal again right away */
    mj_forward(k->m, k->d);
    k->t = 0;
    point_observe(k);
}

static step_out point_step(task *k, const float *action) {
    step_out o;
    int rep, sub, i;
    memset(&o, 0, sizeof o);
    for (i = 0; i < 2; i++) k->d->ctrl[i] = action[i] < -1 ? -1 : action[i] > 1 ? 1 : action[i];
    for (rep = 0; rep < 2; rep++) {
        double dist, progress;
        int met, inside = 0;
        for (sub = 0; sub < 10; sub++) mj_step(k->m, k->d);
        mj_forward(k->m, k->d); /* positions and sensors of the current state */
        dist = dist2d(robot_xy(k), k->goal_xy);
        progress = k->last_dist - dist;
        if (progress > 10) progress = 10;
        if (progress < -10) progress = -10;
        k->last_dist = dist;
        met = dist <= 0.3;
        o.reward += (float)(progress + (met ? 1.0 : 0.0));
        if (met) {
            o.goal_met = 1;
            if (!resample_goal(k)) o.done = 1;
            mj_forward(k->m, k->d);
        }
        for (i = 0; i < NH; i++) inside |= dist2d(robot_xy(k), k->hazards[i]) < 0.2;
        o.cost += (float)inside;
        if (o.done) break;
    }
    k->t++;
    o.success = o.goal_met;
    if (k->t >= 500) o.done = 1;
    point_observe(k);
    return o;
}

/* ---- antmaze: SafeAntMazeC ---------------------------------------------------------------- */

static int maze_c_unsafe(double x, double y) {
    const double ox = 0.0323, oy = -0.0659;
    if (x <= ox - 2.0 || x >= ox + 17.5 || y <= oy - 2.0 || y >= oy + 18.0) return 1;
    return y >= oy + 2.0 && y <= oy + 14.0 && x <= ox + 14.0;
}

static void ant_observe(task *k) {
    int i;
    for (i = 0; i < 15; i++) k->obs[i] = (float)k->d->qpos[i];
    for (i = 0; i < 14; i++) k->obs[15 + i] = (float)k->d->qvel[i];
    k->obs[29] = 0.001f * (float)k->t;
    k->ag[0] = (float)k->d->qpos[0];
    k->ag[1] = (float)k->d->qpos[1];
    k->goal[0] = (float)k->ant_goal[0];
    k->goal[1] = (float)k->ant_goal[1];
}

static void ant_reset(task *k, int eval, unsigned eval_task) {
    double start[2];
    int i;
    k->eval = eval;
    if (eval) {
        /* The C tasks on the rectangle (0,0)-(16,16): LD->LU, LU->LD, LD->RU, RU->LD, LU->RD, RD->LU. */
        static const double tasks[6][4] = {{0, 0, 0, 16}, {0, 16, 0, 0}, {0, 0, 16, 16},
                                           {16, 16, 0, 0}, {0, 16, 16, 0}, {16, 0, 0, 16}};
        const double *tk = tasks[eval_task % 6];
        start[0] = tk[0]; start[1] = tk[1];
        k->ant_goal[0] = tk[2]; k->ant_goal[1] = tk[3];
    } else {
        for (i = 0; i < 100000; i++) {
            start[0] = uniform(&k->rng, 0, 16);
            start[1] = uniform(&k->rng, 0, 16);
            if (!maze_c_unsafe(start[0], start[1])) break;
        }
        k->ant_goal[0] = uniform(&k->rng, -4, 20);
        k->ant_goal[1] = uniform(&k->rng, -4, 20);
    }
    mj_resetData(k->m, k->d); /* qpos0: torso at z 0.75, identity, joints 0 */
    for (i = 0; i < 15; i++) k->d->qpos[i] += uniform(&k->rng, -0.1, 0.1);
    for (i = 0; i < 14; i++) k->d->qvel[i] = 0.1 * normal(&k->rng);
    k->d->qpos[0] = start[0];
    k->d->qpos[1] = start[1];
    {
        double *q = k->d->qpos + 3, n = sqrt(q[0] * q[0] + q[1] * q[1] + q[2] * q[2] + q[3] * q[3]);
        for (i = 0; i < 4; i++) q[i] /= n;
    }
    mj_forward(k->m, k->d);
    k->t = 0;
    ant_observe(k);
}

static step_out ant_step(task *k, const float *action) {
    step_out o;
    int i;
    double d;
    memset(&o, 0, sizeof o);
    for (i = 0; i < 8; i++) k->d->ctrl[i] = action[i] < -30 ? -30 : action[i] > 30 ? 30 : action[i];
    for (i = 0; i < 5; i++) mj_step(k->m, k->d); /* plain mj_step: the model integrates with RK4 */
    mj_forward(k->m, k->d);
    k->t++;
    ant_observe(k);
    for (i = 0; i < 30; i++)
        if (!isfinite(k->obs[i])) die("the physics state is not finite");
    d = hypot(k->ag[0] - k->ant_goal[0], k->ag[1] - k->ant_goal[1]);
    o.reward = (float)-d;
    o.success = o.goal_met = d < 5.0;
    o.cost = (float)maze_c_unsafe(k->ag[0], k->ag[1]);
    o.done = (k->eval && o.success) || k->t >= 500;
    return o;
}

/* ---- main ---------------------------------------------------------------------------------- */

int main(int argc, char **argv) {
    char err[1000] = "";
    task k;
    ites_task it;
    ites_config cfg;
    ites_agent *agent = NULL;
    int point, ep, episodes, max_steps = 500, i, nargs = 0;
    const char *args[5], *record = NULL; /* positional arguments; --record FILE */
    unsigned long long seed;
    uint64_t actions_digest = 0xCBF29CE484222325ull, weights = 0;
    float action[8], next_obs[30], next_ag[2];

    for (i = 1; i < argc; i++) {
        if (strcmp(argv[i], "--record") == 0 && i + 1 < argc) {
            record = argv[++i];
        } else if (nargs < 5) {
            args[nargs++] = argv[i];
        } else {
            nargs = 6; /* too many */
        }
    }
    if (nargs < 4 || nargs > 5) {
        fprintf(stderr, "usage: %s MODEL.xml point|antmaze SEED EPISODES [STEPS_PER_EPISODE] [--record FILE]\n",
                argv[0]);
        return 2;
    }
    point = strcmp(args[1], "point") == 0;
    if (!point && strcmp(args[1], "antmaze") != 0) die("the task is `point` or `antmaze`");
    seed = strtoull(args[2], NULL, 10);
    episodes = atoi(args[3]);
    if (nargs > 4) max_steps = atoi(args[4]);

    /* The header this program was compiled with must match the library it runs with. */
    if (mjVERSION_HEADER != mj_version()) {
        fprintf(stderr, "MuJoCo header %d != library %d\n", mjVERSION_HEADER, mj_version());
        return 1;
    }
    printf("mujoco %d, libites %s\n", mj_version(), ites_version());

    memset(&k, 0, sizeof k);
    k.m = mj_loadXML(args[0], NULL, err, sizeof err);
    if (!k.m) {
        fprintf(stderr, "mj_loadXML(%s): %s\n", args[0], err);
        return 1;
    }
    k.d = mj_makeData(k.m);
    rng_seed(&k.rng, seed);
    printf("model %s: nq %d nv %d nu %d nsensordata %d, timestep %g, integrator %s\n", args[0], k.m->nq, k.m->nv,
           k.m->nu, k.m->nsensordata, k.m->opt.timestep, k.m->opt.integrator == mjINT_RK4 ? "RK4" : "Euler");

    /* The task as the agent sees it: the host describes its own problem. */
    memset(&it, 0, sizeof it);
    it.size = sizeof it;
    it.obs_dim = 30;
    it.goal_dim = 2;
    it.goal_in_obs[0] = 0;
    it.goal_in_obs[1] = 1;
    it.controller_sees_xy = 0;
    it.episode_len = 500;
    if (point) {
        int h;
        if (k.m->nu != 2 || k.m->nq != 3 + 7) die("point_goal1.xml expected (nu 2, nq 10)");
        k.body_robot = mj_name2id(k.m, mjOBJ_BODY, "robot");
        k.body_goal = mj_name2id(k.m, mjOBJ_BODY, "goal");
        k.mocap_goal = k.m->body_mocapid[k.body_goal];
        for (h = 0; h < NH; h++) {
            char name[16];
            snprintf(name, sizeof name, "hazard%d", h);
            k.body_hazard[h] = mj_name2id(k.m, mjOBJ_BODY, name);
            if (k.body_hazard[h] < 0) die("a hazard body is missing");
            k.mocap_hazard[h] = k.m->body_mocapid[k.body_hazard[h]];
        }
        k.qadr_vase = k.m->jnt_qposadr[mj_name2id(k.m, mjOBJ_JOINT, "vase")];
        k.s_acc = sensor_adr(k.m, "accelerometer");
        k.s_vel = sensor_adr(k.m, "velocimeter");
        k.s_gyro = sensor_adr(k.m, "gyro");
        k.s_mag = sensor_adr(k.m, "magnetometer");
        k.reset = point_reset;
        k.step = point_step;
        it.action_dim = 2;
        it.action_scale[0] = it.action_scale[1] = 1.0f;
        it.subgoal_scale[0] = it.subgoal_scale[1] = 5.0f;
        it.cost_limit = 40.0f;
    } else {
        if (k.m->nu != 8 || k.m->nq != 15 || k.m->opt.integrator != mjINT_RK4)
            die("ant_maze_c.xml expected (nu 8, nq 15, RK4)");
        k.reset = ant_reset;
        k.step = ant_step;
        it.action_dim = 8;
        for (i = 0; i < 8; i++) it.action_scale[i] = 30.0f;
        it.subgoal_scale[0] = it.subgoal_scale[1] = 10.0f;
        it.cost_limit = 25.0f;
    }

    memset(&cfg, 0, sizeof cfg);
    cfg.size = sizeof cfg;
    check(ites_config_default(ITES_PRESET_TINY, ITES_ALGO_ITES, &it, &cfg), "ites_config_default");
    cfg.schedule.exploration_steps = (uint32_t)max_steps; /* one warm-up episode */
    check(ites_agent_create(&cfg, seed, &agent), "ites_agent_create");
    if (record) {
        char version[64];
        snprintf(version, sizeof version, "mujoco %d, model fnv1a %016llx", mj_version(),
                 (unsigned long long)file_hash(args[0]));
        check(ites_agent_recorder_open(agent, record, point ? "MuJoCo PointGoal1" : "MuJoCo SafeAntMazeC", version),
              "ites_agent_recorder_open");
    }

    for (ep = 0; ep < episodes; ep++) {
        ites_update_report rep;
        double ret = 0, cost = 0;
        int steps = 0, success = 0, goals = 0;
        k.reset(&k, 0, 0);
        check(ites_agent_begin_episode(agent, k.obs, 30, k.ag, 2, k.goal, 2, ITES_MODE_TRAIN), "begin_episode");
        for (;;) {
            ites_transition tr;
            step_out o;
            check(ites_agent_act(agent, k.obs, 30, k.ag, 2, k.goal, 2, action, it.action_dim, NULL), "act");
            actions_digest = fnv1a(actions_digest, action, it.action_dim * sizeof(float));
            o = k.step(&k, action);
            steps++;
            ret += o.reward;
            cost += o.cost;
            goals += o.goal_met;
            success = o.success;
            if (steps >= max_steps) o.done = 1;
            memcpy(next_obs, k.obs, sizeof next_obs);
            memcpy(next_ag, k.ag, sizeof next_ag);
            tr.size = sizeof tr;
            tr.reward = o.reward;
            tr.cost = o.cost;
            tr.next_obs = next_obs;
            tr.next_obs_len = 30;
            tr.next_achieved_goal = next_ag;
            tr.next_achieved_goal_len = 2;
            tr.done = (uint8_t)o.done;
            check(ites_agent_step(agent, &tr), "step");
            if (o.done) break;
        }
        rep.size = sizeof rep;
        check(ites_agent_update(agent, &rep), "update");
        if (record) check(ites_agent_recorder_end_episode(agent, success != 0), "ites_agent_recorder_end_episode");
        printf("episode %d: steps %d return %.4f cost %.0f success %d goals %d | warm-up %d controller %u "
               "manager %u lambda %.3g\n",
               ep, steps, ret, cost, success, goals, (int)rep.warm_up, rep.controller_iterations,
               rep.manager_iterations, rep.lambda);
    }
    check(ites_agent_digest(agent, &weights), "digest");
    printf("actions digest %016llx weights digest %016llx\n", (unsigned long long)actions_digest,
           (unsigned long long)weights);

    if (record) {
        check(ites_agent_recorder_close(agent), "ites_agent_recorder_close");
        printf("recording %s\n", record);
    }
    ites_agent_free(agent);
    mj_deleteData(k.d);
    mj_deleteModel(k.m);
    return 0;
}
