//! TD3 learns a small continuous-control task from a fixed seed.
//!
//! The task: a 2-D point mass with velocity, force limits and damping must reach a random
//! target (a new one every episode). Observation `[pos, vel, target − pos]` (6), action a
//! force in `[−1, 1]²`, dynamics `v ← v + dt·(gain·F − damping·v)`, `p ← p + dt·v`
//! (dt 0.1, gain 2, damping 1: top speed 2, so crossing the arena takes about 20 steps),
//! episodes of 40 steps, dense reward `−‖target − pos‖`. An episode succeeds when the final
//! distance is below 0.15. Start and target are uniform in `[−1, 1]²`.
//!
//! Claim: from seed 7, after 6 000 environment steps (1 000 uniform warm-up steps, then one
//! TD3 update per step) the deterministic policy succeeds on at least 80 % of 100 held-out
//! episodes, while the untrained policy and a uniform random policy succeed on at most 10 %.

use ites::math::Rng;
use ites::rl::{Td3, Td3Config};

const DT: f32 = 0.1;
const GAIN: f32 = 2.0;
const DAMPING: f32 = 1.0;
const STEPS: usize = 40;
const RADIUS: f32 = 0.15;

const SEED: u64 = 7;
const WARMUP: usize = 1_000;
const BUDGET: usize = 6_000;
const EVAL_EPISODES: usize = 100;
const MIN_SUCCESS: f64 = 0.8;
const MAX_BASELINE_SUCCESS: f64 = 0.1;

#[derive(Clone, Copy)]
struct PointMass {
    pos: [f32; 2],
    vel: [f32; 2],
    target: [f32; 2],
}

impl PointMass {
    fn reset(rng: &mut Rng) -> PointMass {
        let mut u = || rng.range_f32(-1.0, 1.0);
        PointMass { pos: [u(), u()], vel: [0.0; 2], target: [u(), u()] }
    }

    fn obs(&self) -> [f32; 6] {
        let d = self.delta();
        [self.pos[0], self.pos[1], self.vel[0], self.vel[1], d[0], d[1]]
    }

    fn delta(&self) -> [f32; 2] {
        [self.target[0] - self.pos[0], self.target[1] - self.pos[1]]
    }

    fn distance(&self) -> f32 {
        let d = self.delta();
        libm::sqrtf(d[0] * d[0] + d[1] * d[1])
    }

    /// One step with force `a` (clipped to ±1); returns the reward.
    fn step(&mut self, a: &[f32]) -> f32 {
        for (i, &f) in a.iter().enumerate().take(2) {
            let f = f.clamp(-1.0, 1.0);
            self.vel[i] += DT * (GAIN * f - DAMPING * self.vel[i]);
            self.pos[i] += DT * self.vel[i];
        }
        -self.distance()
    }
}

fn config() -> Td3Config {
    Td3Config {
        hidden: vec![64, 64],
        actor_lr: 1e-3,
        critic_lr: 1e-3,
        critic_weight_decay: 0.0,
        gamma: 0.9,
        tau: 0.01,
        policy_noise: 0.2,
        noise_clip: 0.5,
        expl_sigma: 0.2,
        policy_delay: 2,
        batch: 128,
        buffer_capacity: BUDGET,
    }
}

/// Success rate and mean final distance of `policy` on `EVAL_EPISODES` episodes from the
/// held-out stream.
fn evaluate(mut policy: impl FnMut(&[f32; 6], &mut [f32; 2])) -> (f64, f64) {
    let mut rng = Rng::stream(SEED, "td3_learning.eval");
    let (mut wins, mut dist) = (0usize, 0.0f64);
    let mut a = [0.0f32; 2];
    for _ in 0..EVAL_EPISODES {
        let mut env = PointMass::reset(&mut rng);
        for _ in 0..STEPS {
            policy(&env.obs(), &mut a);
            env.step(&a);
        }
        wins += (env.distance() < RADIUS) as usize;
        dist += env.distance() as f64;
    }
    (wins as f64 / EVAL_EPISODES as f64, dist / EVAL_EPISODES as f64)
}

#[test]
fn td3_learns_point_mass_reaching() {
    let mut init = Rng::stream(SEED, "td3_learning.init");
    let mut td3 = Td3::new(&config(), 6, &[1.0, 1.0], &mut init).unwrap();
    let mut noise = Rng::stream(SEED, "td3_learning.explore");
    let mut batch = Rng::stream(SEED, "td3_learning.batch");
    let mut env_rng = Rng::stream(SEED, "td3_learning.env");

    let (untrained, untrained_dist) = evaluate(|o, a| td3.act(o, false, &mut noise, a).unwrap());
    let mut random_rng = Rng::stream(SEED, "td3_learning.random");
    let (random, random_dist) = evaluate(|_, a| {
        for v in a.iter_mut() {
            *v = random_rng.range_f32(-1.0, 1.0);
        }
    });

    let mut env = PointMass::reset(&mut env_rng);
    let mut t_ep = 0;
    let mut a = [0.0f32; 2];
    for t in 0..BUDGET {
        let s = env.obs();
        if t < WARMUP {
            td3.random_action(&mut noise, &mut a).unwrap();
        } else {
            td3.act(&s, true, &mut noise, &mut a).unwrap();
        }
        let r = env.step(&a);
        t_ep += 1;
        // The time limit is a truncation, not a terminal state: bootstrap through it.
        td3.store(&s, &a, r, &env.obs(), false).unwrap();
        if t >= WARMUP {
            td3.update(&mut batch);
        }
        if t_ep == STEPS {
            env = PointMass::reset(&mut env_rng);
            t_ep = 0;
        }
    }

    let (trained, trained_dist) = evaluate(|o, a| td3.act(o, false, &mut noise, a).unwrap());
    eprintln!(
        "success: trained {trained:.2} (mean final distance {trained_dist:.3}), untrained {untrained:.2} \
         ({untrained_dist:.3}), random {random:.2} ({random_dist:.3})"
    );
    assert!(untrained <= MAX_BASELINE_SUCCESS, "untrained policy already succeeds {untrained}");
    assert!(random <= MAX_BASELINE_SUCCESS, "random policy already succeeds {random}");
    assert!(trained >= MIN_SUCCESS, "TD3 success {trained} < {MIN_SUCCESS} after {BUDGET} steps");
    assert!(trained_dist < 0.5 * untrained_dist.min(random_dist));
}
