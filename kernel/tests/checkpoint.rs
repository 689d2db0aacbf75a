//! Checkpoints: a run saved at any step and resumed in a fresh agent continues bit for bit;
//! bad files are refused with the agent untouched; a policy acts like the trained agent.

#[path = "support/point_world.rs"]
mod point_world;

use ites::ites::checkpoint::{self, Kind};
use ites::ites::{Agent, Algo, CheckpointErrorKind as K, Config, Error, Mode, Preset, Transition};
use ites::math::Rng;
use point_world::PointWorld;

fn tiny(algo: Algo) -> Config {
    let mut c = Config::preset(Preset::Tiny, algo, PointWorld::task(30));
    c.schedule.exploration_steps = 90;
    c.schedule.eval_every_steps = 150;
    c
}

/// The host's side of a run, advanced one call at a time so a checkpoint can fall anywhere:
/// mid-episode, between an episode's last step and its update, or after the update.
#[derive(Clone)]
struct Host {
    env: PointWorld,
    rng: Rng,
    in_episode: bool,
    update_due: bool,
}

impl Host {
    fn new(seed: u64) -> Host {
        Host {
            env: PointWorld::new(30),
            rng: Rng::stream(seed, "test.env"),
            in_episode: false,
            update_due: false,
        }
    }

    /// One call into the agent; what it returned goes into `log` as bits.
    fn tick(&mut self, agent: &mut Agent, log: &mut Vec<u64>) {
        if self.update_due {
            let r = agent.update().unwrap();
            self.update_due = false;
            log.extend([
                r.total_steps,
                r.pretrain_rounds as u64,
                r.cost_model_loss.to_bits() as u64,
                r.world_model_holdout_mse.to_bits() as u64,
                r.controller_critic_loss.to_bits() as u64,
                r.controller_actor_loss.to_bits() as u64,
                r.imagined_safety.to_bits() as u64,
                r.manager_critic_loss.to_bits() as u64,
                r.manager_actor_loss.to_bits() as u64,
                r.adjacency_loss.to_bits() as u64,
                r.lambda.to_bits(),
                r.eval_due as u64,
            ]);
            return;
        }
        if !self.in_episode {
            self.env.reset(&mut self.rng);
            let o = self.env.s;
            agent.begin_episode(&o, &o[..2], &self.env.g, Mode::Train).unwrap();
            self.in_episode = true;
        }
        let o = self.env.s;
        let mut a = [0.0f32; 2];
        let info = agent.act(&o, &o[..2], &self.env.g, &mut a).unwrap();
        log.extend(a.iter().map(|v| v.to_bits() as u64));
        log.push(info.new_subgoal as u64);
        let (r, c, done) = self.env.step(&a);
        let s2 = self.env.s;
        agent
            .step(&Transition { reward: r, cost: c, next_obs: &s2, next_achieved_goal: &s2[..2], done })
            .unwrap();
        if done {
            self.in_episode = false;
            self.update_due = true;
        }
    }
}

const TICKS: usize = 14 * 31;

#[test]
fn a_resumed_run_continues_bit_for_bit_for_every_variant() {
    let mut pick = Rng::stream(2026, "test.save_points");
    for algo in Algo::ALL {
        let name = algo.name();
        let cfg = tiny(algo);
        // Save points: in the warm-up, at the update that ends it, at an episode's last
        // step (update due), right after an update, and a random one.
        let random = 100 + pick.below(TICKS as u64 - 120) as usize;
        for at in [40, 92 * 31 / 30, 5 * 31 - 1, 7 * 31, random] {
            let mut a = Agent::new(&cfg, 17).unwrap();
            let mut host = Host::new(3);
            let mut log_a = Vec::new();
            for _ in 0..at {
                host.tick(&mut a, &mut log_a);
            }
            let bytes = a.save_checkpoint(&[]).unwrap();
            assert_eq!(bytes.len(), a.checkpoint_size(&[]).unwrap());
            let mut b = Agent::from_checkpoint(&bytes).unwrap();
            assert_eq!(b.digest(), a.digest(), "{name} @ {at}: digest after loading");
            assert!(b.save_checkpoint(&[]).unwrap() == bytes, "{name} @ {at}: save(load(x)) = x");
            let mut host_b = host.clone();
            let (mut rest_a, mut rest_b) = (Vec::new(), Vec::new());
            for _ in at..TICKS {
                host.tick(&mut a, &mut rest_a);
                host_b.tick(&mut b, &mut rest_b);
            }
            assert_eq!(rest_a.len(), rest_b.len());
            if let Some(i) = rest_a.iter().zip(&rest_b).position(|(x, y)| x != y) {
                panic!("{name} @ {at}: the resumed run differs at output {i} of {}", rest_a.len());
            }
            assert_eq!(a.digest(), b.digest(), "{name} @ {at}: final digest");
            assert!(
                a.save_checkpoint(&[]).unwrap() == b.save_checkpoint(&[]).unwrap(),
                "{name} @ {at}: final state"
            );
        }
    }
}

#[test]
fn loading_into_a_used_agent_gives_the_same_agent() {
    let cfg = tiny(Algo::Ites);
    let mut a = Agent::new(&cfg, 5).unwrap();
    let mut other = Agent::new(&cfg, 6).unwrap();
    let (mut ha, mut ho) = (Host::new(1), Host::new(2));
    let mut log = Vec::new();
    for _ in 0..250 {
        ha.tick(&mut a, &mut log);
    }
    for _ in 0..330 {
        ho.tick(&mut other, &mut log);
    }
    let bytes = a.save_checkpoint(&[]).unwrap();
    other.load_checkpoint(&bytes).unwrap();
    assert!(other.save_checkpoint(&[]).unwrap() == bytes);
    let (mut la, mut lo) = (Vec::new(), Vec::new());
    let mut hb = ha.clone();
    for _ in 0..100 {
        ha.tick(&mut a, &mut la);
        hb.tick(&mut other, &mut lo);
    }
    assert_eq!(la, lo);
}

fn expect_kind(r: Result<(), Error>, kind: K, what: &str) {
    match r {
        Err(Error::Checkpoint { kind: k, .. }) if k == kind => {}
        other => panic!("{what}: expected a {kind:?} checkpoint error, got {other:?}"),
    }
}

#[test]
fn bad_files_are_refused_and_leave_the_agent_untouched() {
    let cfg = tiny(Algo::Ites);
    let mut a = Agent::new(&cfg, 5).unwrap();
    let mut host = Host::new(1);
    let mut log = Vec::new();
    for _ in 0..200 {
        host.tick(&mut a, &mut log);
    }
    let good = a.save_checkpoint(&[]).unwrap();
    let mut target = Agent::new(&cfg, 8).unwrap();
    let before = target.save_checkpoint(&[]).unwrap();
    let untouched = |t: &Agent, what: &str| assert!(t.save_checkpoint(&[]).unwrap() == before, "{what}");

    // Truncated at the header, in the table, in the middle, one byte short.
    for cut in [0, 10, 70, good.len() / 2, good.len() - 1] {
        expect_kind(target.load_checkpoint(&good[..cut]), K::Corrupt, "truncated");
        untouched(&target, "truncated");
    }
    // One flipped byte anywhere in a sample of positions (header, table, every section).
    let mut rng = Rng::stream(1, "flip");
    for _ in 0..200 {
        let i = rng.below(good.len() as u64) as usize;
        let mut b = good.clone();
        b[i] ^= 1 << rng.below(8);
        let r = target.load_checkpoint(&b);
        assert!(r.is_err(), "flipped bit at byte {i} was accepted");
        untouched(&target, "flipped byte");
    }
    // Another major version (the header CRC fixed up, so the version check is what refuses).
    let mut v2 = good.clone();
    v2[8] = 2;
    let crc = fix_header_crc(&mut v2);
    assert_ne!(crc, 0);
    expect_kind(target.load_checkpoint(&v2), K::Version, "version");
    // Another configuration.
    let mut other = tiny(Algo::Ites);
    other.controller.beta_imagination = 0.5;
    let mut b = Agent::new(&other, 5).unwrap();
    expect_kind(b.load_checkpoint(&good), K::ConfigMismatch, "config");
    let hrac = Agent::new(&tiny(Algo::Hrac), 5).unwrap().save_checkpoint(&[]).unwrap();
    expect_kind(target.load_checkpoint(&hrac), K::ConfigMismatch, "another algorithm");
    // A policy where a checkpoint is expected, and the reverse.
    let policy = a.save_policy().unwrap();
    expect_kind(target.load_checkpoint(&policy), K::WrongKind, "policy as checkpoint");
    assert!(matches!(Agent::from_policy(&good), Err(Error::Checkpoint { kind: K::WrongKind, .. })));
    untouched(&target, "end");
}

/// Recomputes the header CRC; returns it.
fn fix_header_crc(b: &mut [u8]) -> u32 {
    let n = u32::from_le_bytes(b[24..28].try_into().unwrap()) as usize;
    let end = checkpoint::HEADER_BYTES + checkpoint::ENTRY_BYTES * n;
    let crc = ites::math::persist::crc32_continue(ites::math::persist::crc32(&b[..56]), &b[64..end]);
    b[56..60].copy_from_slice(&crc.to_le_bytes());
    crc
}

/// Recomputes every section's CRC and the header's.
fn refix_section_crcs(b: &mut [u8]) {
    let n = u32::from_le_bytes(b[24..28].try_into().unwrap()) as usize;
    for i in 0..n {
        let e = checkpoint::HEADER_BYTES + checkpoint::ENTRY_BYTES * i;
        let off = u64::from_le_bytes(b[e + 8..e + 16].try_into().unwrap()) as usize;
        let len = u64::from_le_bytes(b[e + 16..e + 24].try_into().unwrap()) as usize;
        let crc = ites::math::persist::crc32(&b[off..off + len]);
        b[e + 4..e + 8].copy_from_slice(&crc.to_le_bytes());
    }
    fix_header_crc(b);
}

#[test]
fn crafted_sections_with_valid_crcs_are_refused_before_anything_changes() {
    let cfg = tiny(Algo::Ites);
    let mut a = Agent::new(&cfg, 5).unwrap();
    let mut host = Host::new(1);
    let mut log = Vec::new();
    for _ in 0..260 {
        host.tick(&mut a, &mut log);
    }
    let good = a.save_checkpoint(&[]).unwrap();
    let mut target = Agent::new(&cfg, 8).unwrap();
    let before = target.save_checkpoint(&[]).unwrap();
    // Every byte of the AGNT section's first 400 bytes, flipped with the CRCs recomputed:
    // either refused by the checking pass (agent untouched) or accepted whole.
    let file = checkpoint::parse(&good).unwrap();
    let agnt = file.section(*b"AGNT").unwrap();
    let start = agnt.as_ptr() as usize - good.as_ptr() as usize;
    let mut refused = 0;
    for i in start..start + 400.min(agnt.len()) {
        let mut b = good.clone();
        b[i] ^= 0x80;
        refix_section_crcs(&mut b);
        match target.load_checkpoint(&b) {
            Err(Error::Checkpoint { kind: K::Corrupt, .. }) => {
                refused += 1;
                assert!(target.save_checkpoint(&[]).unwrap() == before, "byte {i}: refused but changed");
            }
            Err(e) => panic!("byte {i}: unexpected error {e}"),
            Ok(()) => {
                target = Agent::new(&cfg, 8).unwrap();
            }
        }
    }
    assert!(refused > 0, "some crafted bytes (flags, enum tags, lengths) must be refused");
}

#[test]
fn host_sections_travel_with_the_checkpoint() {
    let cfg = tiny(Algo::Hrac);
    let a = Agent::new(&cfg, 5).unwrap();
    let bytes = a.save_checkpoint(&[(*b"HOST", b"loop state"), (*b"ENV0", &[1, 2, 3])]).unwrap();
    let f = checkpoint::parse(&bytes).unwrap();
    assert_eq!(f.section(*b"HOST"), Some(&b"loop state"[..]));
    assert_eq!(f.section(*b"ENV0"), Some(&[1u8, 2, 3][..]));
    assert!(Agent::from_checkpoint(&bytes).is_ok());
    assert!(matches!(a.save_checkpoint(&[(*b"CTRL", b"")]), Err(Error::InvalidArgument { .. })));
}

#[test]
fn a_policy_acts_and_answers_safety_like_the_trained_agent_and_cannot_train() {
    for algo in [Algo::Ites, Algo::Hrac, Algo::Td3Lag] {
        let name = algo.name();
        let cfg = tiny(algo);
        let mut a = Agent::new(&cfg, 5).unwrap();
        let mut host = Host::new(1);
        let mut log = Vec::new();
        for _ in 0..TICKS {
            host.tick(&mut a, &mut log);
        }
        let policy = a.save_policy().unwrap();
        let full = a.save_checkpoint(&[]).unwrap();
        assert!(
            policy.len() * 3 < full.len(),
            "{name}: policy {} bytes, checkpoint {}",
            policy.len(),
            full.len()
        );
        let mut p = Agent::from_policy(&policy).unwrap();
        assert!(p.is_policy());
        // The policy of a policy is the same file.
        assert!(p.save_policy().unwrap() == policy, "{name}: policy round trip");
        assert_eq!(p.source_config(), a.config());
        let mut rng = Rng::stream(9, "eval");
        let mut env = PointWorld::new(30);
        for _ in 0..3 {
            env.reset(&mut rng);
            let mut env_p = env.clone();
            let o = env.s;
            a.begin_episode(&o, &o[..2], &env.g, Mode::Eval).unwrap();
            p.begin_episode(&o, &o[..2], &env.g, Mode::Eval).unwrap();
            loop {
                let (oa, op) = (env.s, env_p.s);
                let (mut xa, mut xp) = ([0.0f32; 2], [0.0f32; 2]);
                a.act(&oa, &oa[..2], &env.g, &mut xa).unwrap();
                p.act(&op, &op[..2], &env_p.g, &mut xp).unwrap();
                assert_eq!(xa.map(f32::to_bits), xp.map(f32::to_bits), "{name}: actions");
                assert_eq!(a.subgoal(), p.subgoal(), "{name}: subgoals");
                let (r, c, done) = env.step(&xa);
                env_p.step(&xp);
                let (sa, sp) = (env.s, env_p.s);
                a.step(&Transition { reward: r, cost: c, next_obs: &sa, next_achieved_goal: &sa[..2], done })
                    .unwrap();
                p.step(&Transition { reward: r, cost: c, next_obs: &sp, next_achieved_goal: &sp[..2], done })
                    .unwrap();
                if cfg.switches().cost_model {
                    let (qa, qp) =
                        (a.safety(&sa, &[0.2, -0.1]).unwrap(), p.safety(&sp, &[0.2, -0.1]).unwrap());
                    assert_eq!(qa.to_bits(), qp.to_bits(), "{name}: safety");
                }
                if done {
                    break;
                }
            }
        }
        let o = env.s;
        assert!(matches!(p.begin_episode(&o, &o[..2], &env.g, Mode::Train), Err(Error::State(_))));
        assert!(matches!(p.update(), Err(Error::State(_))));
        assert!(matches!(p.save_checkpoint(&[]), Err(Error::State(_))));
        assert_eq!(Agent::file_config(&policy).unwrap().0, Kind::Policy);
    }
}

#[test]
fn no_checkpoint_while_an_update_is_unfinished() {
    let cfg = tiny(Algo::Ites);
    let mut a = Agent::new(&cfg, 5).unwrap();
    let mut host = Host::new(1);
    let mut log = Vec::new();
    // Up to an episode end after the warm-up, then one slice of the update.
    while !(host.update_due && a.total_steps() > 200) {
        host.tick(&mut a, &mut log);
    }
    let rep = a.update_slice(1).unwrap();
    assert!(!rep.finished);
    assert!(matches!(a.save_checkpoint(&[]), Err(Error::State(_))));
    let ok = Agent::new(&cfg, 5).unwrap().save_checkpoint(&[]).unwrap();
    assert!(matches!(a.load_checkpoint(&ok), Err(Error::State(_))));
    while !a.update_slice(1000).unwrap().finished {}
    assert!(a.save_checkpoint(&[]).is_ok());
}
