//! Unit tests of initialisation, specs, slots and digests (gradients are checked in
//! `tests/nn_gradcheck.rs`, allocations in `tests/nn_alloc.rs`).

use super::*;
use crate::math::Rng;

/// The bit patterns of `v`, for comparisons that must hold bit for bit.
fn bits(v: &[f32]) -> Vec<u32> {
    v.iter().map(|x| x.to_bits()).collect()
}

fn moments(v: &[f32]) -> (f64, f64) {
    let n = v.len() as f64;
    let mean = v.iter().map(|&x| x as f64).sum::<f64>() / n;
    let var = v.iter().map(|&x| (x as f64 - mean).powi(2)).sum::<f64>() / n;
    (mean, var)
}

#[test]
fn torch_default_init_is_uniform_in_one_over_sqrt_fan_in() {
    let spec = MlpSpec::new(50, &[200], 120);
    let net = Mlp::new(&spec, 1, 1, &mut Rng::stream(1, "init"));
    for l in 0..2 {
        let (i, _) = spec.layer_dims(l);
        let bound = 1.0 / (i as f64).sqrt();
        let (wt, b) = net.layer_params(l);
        for v in wt.iter().chain(b) {
            assert!((*v as f64).abs() <= bound, "{v} outside ±{bound}");
        }
        let (mean, var) = moments(wt);
        let want = bound * bound / 3.0;
        assert!(mean.abs() < 4.0 * (want / wt.len() as f64).sqrt(), "mean {mean}");
        assert!((var / want - 1.0).abs() < 0.05, "variance {var} vs {want}");
        assert!(b.iter().any(|&v| v != 0.0));
    }
}

#[test]
fn truncated_normal_init_matches_mbpo() {
    let spec = MlpSpec::new(38, &[200], 200).init(Init::TruncatedNormal);
    let net = Mlp::new(&spec, 1, 1, &mut Rng::stream(2, "init"));
    for l in 0..2 {
        let (i, _) = spec.layer_dims(l);
        let sigma = 1.0 / (2.0 * (i as f64).sqrt());
        let (wt, b) = net.layer_params(l);
        assert!(wt.iter().all(|&w| (w as f64).abs() < 2.0 * sigma + 1e-7));
        assert!(b.iter().all(|&v| v == 0.0));
        // A standard normal truncated at ±2 has standard deviation 0.8796.
        let (mean, var) = moments(wt);
        assert!(mean.abs() < 4.0 * sigma / (wt.len() as f64).sqrt(), "mean {mean}");
        assert!(
            (var.sqrt() / (0.8796 * sigma) - 1.0).abs() < 0.03,
            "std {} vs {}",
            var.sqrt(),
            0.8796 * sigma
        );
    }
}

#[test]
fn digests_follow_the_seed() {
    let spec = MlpSpec::new(6, &[9, 9], 2);
    let a = Mlp::new(&spec, 1, 1, &mut Rng::stream(5, "net"));
    let b = Mlp::new(&spec, 1, 1, &mut Rng::stream(5, "net"));
    let c = Mlp::new(&spec, 1, 1, &mut Rng::stream(6, "net"));
    assert_eq!(a.digest(), b.digest());
    assert_eq!(a.params(), b.params());
    assert_ne!(a.digest(), c.digest());
    let e = Ensemble::new(&spec, 3, 1, 1, &mut Rng::stream(5, "net"));
    // Member 0 is drawn first from the same stream, so it equals `a`.
    assert_eq!(e.member_params(0), a.params());
    assert_ne!(e.member_params(0), e.member_params(1));
}

#[test]
fn spec_validation() {
    assert_eq!(MlpSpec::new(0, &[3], 1).validate(), Err(SpecError::ZeroInputs));
    assert_eq!(MlpSpec::new(2, &[3], 0).validate(), Err(SpecError::ZeroOutputs));
    assert_eq!(MlpSpec::new(2, &[3, 0], 1).validate(), Err(SpecError::ZeroWidth { layer: 1 }));
    let s = MlpSpec::new(2, &[3], 2).out_act(OutAct::ScaledTanh(vec![1.0]));
    assert_eq!(s.validate(), Err(SpecError::ScaleLen { got: 1, want: 2 }));
    let s = MlpSpec::new(2, &[3], 1).out_act(OutAct::ScaledTanh(vec![f32::NAN]));
    assert_eq!(s.validate(), Err(SpecError::NonFiniteScale));
    assert_eq!(MlpSpec::new(2, &[3], 1).validate(), Ok(()));
    assert_eq!(MlpSpec::new(2, &[3], 1).param_count(), 2 * 3 + 3 + 3 + 1);
}

#[test]
fn slots_are_independent() {
    let spec = MlpSpec::new(3, &[4], 2).hidden_act(Activation::Tanh);
    let mut net = Mlp::new(&spec, 4, 2, &mut Rng::stream(7, "slots"));
    let x0 = [0.1, 0.2, 0.3, -0.5, 0.4, 0.0];
    let x1 = [1.0, -1.0, 0.5];
    let y0 = net.forward(0, &x0, 2).to_vec();
    let y1 = net.forward(1, &x1, 1).to_vec();
    assert_eq!(net.output(0), &y0[..]);
    assert_eq!(net.output(1), &y1[..]);
    assert_eq!((net.rows(0), net.rows(1)), (Some(2), Some(1)));
    // The same row gives the same bits whatever the batch around it.
    let y = net.forward(1, &x0[3..], 1).to_vec();
    assert_eq!(&y[..], &y0[2..]);
}

#[test]
#[should_panic(expected = "has no forward pass")]
fn backward_needs_a_forward_pass() {
    let spec = MlpSpec::new(3, &[4], 2);
    let mut net = Mlp::new(&spec, 4, 2, &mut Rng::stream(8, "slots"));
    net.backward(1, &[], None, true);
}

#[test]
#[should_panic(expected = "exceed slot")]
fn forward_rejects_too_many_rows() {
    let spec = MlpSpec::new(1, &[2], 1);
    let mut net = Mlp::new(&spec, 2, 1, &mut Rng::stream(9, "slots"));
    net.forward(0, &[0.0; 3], 3);
}

/// A few training steps of an MLP and an ensemble from fixed seeds; the parameter digests
/// are frozen, so any change in the bits of a kernel, activation, loss or Adam is caught.
fn train_digests() -> (u64, u64) {
    let mut rng = Rng::stream(2024, "golden");
    let spec =
        MlpSpec::new(7, &[16, 16], 3).hidden_act(Activation::Swish).out_act(OutAct::ScaledTanh(vec![2.0; 3]));
    let mut net = Mlp::new(&spec, 32, 1, &mut rng);
    let mut target = net.clone();
    let x: Vec<f32> = (0..32 * 7).map(|_| rng.range_f32(-1.0, 1.0)).collect();
    let t: Vec<f32> = (0..32 * 3).map(|_| rng.range_f32(-1.0, 1.0)).collect();
    let mut g = vec![0.0; 32 * 3];
    let cfg = AdamConfig::new(1e-2).weight_decay(1e-4);
    for _ in 0..20 {
        net.zero_grad();
        let y = net.forward(0, &x, 32).to_vec();
        loss::huber(&y, &t, &mut g);
        net.backward(0, &g, None, true);
        net.adam_step(&cfg);
        target.polyak_from(&net, 0.005);
    }
    let wspec = MlpSpec::new(7, &[12, 12], 6).hidden_act(Activation::Swish).init(Init::TruncatedNormal);
    let mut ens = Ensemble::new(&wspec, 3, 24, 1, &mut rng);
    for l in 0..3 {
        ens.set_layer_l2(l, 1e-3 * (l + 1) as f32);
    }
    let route: Vec<u8> = (0..24).map(|r| (r / 8) as u8).collect();
    let (mx, mn) = ([0.5f32; 3], [-10.0f32; 3]);
    let mut y = vec![0.0; 24 * 6];
    let mut gy = vec![0.0; 24 * 6];
    for _ in 0..20 {
        ens.zero_grad();
        ens.forward_routed(0, &x[..24 * 7], &route, 24, &mut y);
        for e in 0..3 {
            let r = e * 8..(e + 1) * 8;
            loss::gaussian_nll(
                &y[r.start * 6..r.end * 6],
                &t[r.start * 3..r.end * 3],
                3,
                &mx,
                &mn,
                &mut gy[r.start * 6..r.end * 6],
            );
        }
        ens.backward_routed(0, &gy, None, true);
        ens.adam_step(&AdamConfig::new(1e-2));
    }
    (target.digest() ^ net.digest().rotate_left(1), ens.digest())
}

#[test]
fn golden_training_digests() {
    let (a, b) = train_digests();
    assert_eq!((a, b), train_digests(), "not reproducible within a run");
    assert_eq!((a, b), (0x70ec_b821_30dd_1b78, 0x28e7_3cfb_4fd8_8d5e), "digests {a:#018x} {b:#018x}");
}

/// Adam and Polyak give the same bits on every available SIMD path (odd lengths, so the
/// vector bodies and the scalar tails both run; with and without either decay).
#[test]
fn adam_and_polyak_paths_agree_bitwise() {
    use crate::math::available_paths;
    use optim::{AdamStep, polyak_on};
    let mut rng = Rng::stream(31, "adam.paths");
    for &len in &[0usize, 1, 7, 15, 16, 17, 33, 300, 1001] {
        let p0: Vec<f32> = (0..len).map(|_| rng.range_f32(-2.0, 2.0)).collect();
        let grads: Vec<Vec<f32>> = (0..3)
            .map(|k| (0..len).map(|_| rng.range_f32(-1.0, 1.0) * 10f32.powi(-2 * k)).collect())
            .collect();
        for (wd, l2) in [(0.0, 0.0), (1e-4, 0.0), (0.0, 0.3), (0.05, 0.3)] {
            let cfg = AdamConfig::new(3e-3).weight_decay(wd);
            let run = |path| {
                let (mut p, mut m, mut v) = (p0.clone(), vec![0.0f32; len], vec![0.0f32; len]);
                for (t, g) in grads.iter().enumerate() {
                    AdamStep::new(&cfg, t as u64 + 1).apply_on(path, &mut p, g, &mut m, &mut v, l2);
                }
                let mut tgt = p0.clone();
                polyak_on(path, &mut tgt, &p, 0.005);
                (p, m, v, tgt)
            };
            let (p, m, v, tgt) = run(crate::math::Path::Scalar);
            assert!(len == 0 || p != p0, "Adam moved nothing");
            for &path in available_paths() {
                let (q, mq, vq, tq) = run(path);
                assert_eq!(bits(&q), bits(&p), "{path:?} len {len} params");
                assert_eq!(bits(&mq), bits(&m), "{path:?} len {len} m");
                assert_eq!(bits(&vq), bits(&v), "{path:?} len {len} v");
                assert_eq!(bits(&tq), bits(&tgt), "{path:?} len {len} polyak");
            }
        }
    }
}

/// Training an ensemble member by member (`forward_member`, `backward_member_set_grads`)
/// gives the bits of one routed pass over all members' rows with `backward_routed_set_grads`,
/// and leaves the gradients of members not yet run as they were.
#[test]
fn member_by_member_equals_one_routed_pass() {
    let mut rng = Rng::stream(9, "member.by.member");
    let spec = MlpSpec::new(5, &[9, 11], 4).hidden_act(Activation::Swish).init(Init::TruncatedNormal);
    let (e_n, cnt) = (3, 10);
    let mut routed = Ensemble::new(&spec, e_n, e_n * cnt, 1, &mut rng);
    let mut single = routed.clone();
    let x: Vec<f32> = (0..e_n * cnt * 5).map(|_| rng.range_f32(-1.0, 1.0)).collect();
    let t: Vec<f32> = (0..e_n * cnt * 2).map(|_| rng.range_f32(-1.0, 1.0)).collect();
    let route: Vec<u8> = (0..e_n * cnt).map(|r| (r / cnt) as u8).collect();
    let (mx, mn) = ([0.5f32; 2], [-10.0f32; 2]);
    let cfg = AdamConfig::new(1e-2);
    for _ in 0..5 {
        let mut y = vec![0.0; e_n * cnt * 4];
        let mut gy = vec![0.0; e_n * cnt * 4];
        routed.forward_routed(0, &x, &route, e_n * cnt, &mut y);
        for e in 0..e_n {
            let (r, w) = (e * cnt..(e + 1) * cnt, cnt * 4);
            loss::gaussian_nll(
                &y[e * w..(e + 1) * w],
                &t[r.start * 2..r.end * 2],
                2,
                &mx,
                &mn,
                &mut gy[e * w..(e + 1) * w],
            );
        }
        routed.backward_routed_set_grads(0, &gy);

        single.grads_mut().fill(f32::NAN);
        for e in 0..e_n {
            let mut g = vec![0.0; cnt * 4];
            let out = single.forward_member(e, 0, &x[e * cnt * 5..(e + 1) * cnt * 5], cnt).to_vec();
            loss::gaussian_nll(&out, &t[e * cnt * 2..(e + 1) * cnt * 2], 2, &mx, &mn, &mut g);
            single.backward_member_set_grads(0, &g);
            let np = single.params().len() / e_n;
            assert!(
                single.grads()[(e + 1) * np..].iter().all(|v| v.is_nan()),
                "later members' gradients touched"
            );
        }
        assert_eq!(bits(single.grads()), bits(routed.grads()), "gradients differ");
        routed.adam_step(&cfg);
        single.adam_step(&cfg);
        assert_eq!(single.digest(), routed.digest());
    }
}

/// A routed pass computing only the first outputs gives the full pass's bits for them, and
/// its backward pass the input gradient of the full pass with zero gradients on the others.
#[test]
fn head_of_the_outputs_matches_the_full_pass() {
    let mut rng = Rng::stream(12, "ensemble.head");
    let spec = MlpSpec::new(6, &[10, 13], 8).hidden_act(Activation::Swish).init(Init::TruncatedNormal);
    let (n, cols) = (23, 3);
    let mut ens = Ensemble::with_slot_rows(&spec, 4, &[n, n], &mut rng).with_untransposed_weights();
    let x: Vec<f32> = (0..n * 6).map(|_| rng.range_f32(-1.0, 1.0)).collect();
    let route: Vec<u8> = (0..n).map(|_| rng.below(4) as u8).collect();
    let mut full = vec![0.0; n * 8];
    ens.forward_routed(0, &x, &route, n, &mut full);
    let mut head = vec![0.0; n * cols];
    ens.forward_routed_head(1, &x, &route, n, cols, &mut head);
    let want: Vec<f32> = full.chunks_exact(8).flat_map(|r| r[..cols].to_vec()).collect();
    assert_eq!(bits(&head), bits(&want));
    let dy_head: Vec<f32> = (0..n * cols).map(|_| rng.range_f32(-1.0, 1.0)).collect();
    let mut dy_full = vec![0.0; n * 8];
    for r in 0..n {
        dy_full[r * 8..r * 8 + cols].copy_from_slice(&dy_head[r * cols..(r + 1) * cols]);
    }
    let (mut dx_full, mut dx_head) = (vec![0.0; n * 6], vec![0.0; n * 6]);
    ens.backward_routed(0, &dy_full, Some(&mut dx_full), false);
    ens.backward_routed(1, &dy_head, Some(&mut dx_head), false);
    assert_eq!(bits(&dx_head), bits(&dx_full));
}
