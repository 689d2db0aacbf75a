//! The neural core allocates nothing after construction, and construction allocates exactly
//! what `memory_bytes` announces. Counts are per thread (see `support/counting_alloc.rs`),
//! so tests running in parallel do not disturb each other.

#[path = "support/counting_alloc.rs"]
mod counting_alloc;

#[global_allocator]
static ALLOC: counting_alloc::Counting = counting_alloc::Counting;

use counting_alloc::{count, snapshot};
use ites::math::Rng;
use ites::nn::loss;
use ites::nn::{Activation, AdamConfig, Ensemble, Init, Mlp, MlpSpec, OutAct};

fn specs() -> Vec<MlpSpec> {
    vec![
        MlpSpec::new(40, &[300, 300], 8).out_act(OutAct::ScaledTanh(vec![30.0; 8])),
        MlpSpec::new(38, &[200, 200, 200, 200], 60).hidden_act(Activation::Swish).init(Init::TruncatedNormal),
        MlpSpec::new(5, &[], 1).out_act(OutAct::Sigmoid),
    ]
}

#[test]
fn construction_allocates_exactly_memory_bytes() {
    let mut rng = Rng::stream(1, "alloc.new");
    for spec in specs() {
        let before = snapshot().live;
        let net = Mlp::new(&spec, 16, 3, &mut rng);
        let live = snapshot().live - before;
        assert_eq!(live as usize, Mlp::memory_bytes(&spec, 16, 3), "Mlp {spec:?}");
        drop(net);

        let rows = [64, 8, 8, 1];
        let before = snapshot().live;
        let net = Mlp::with_slot_rows(&spec, &rows, &mut rng);
        let live = snapshot().live - before;
        assert_eq!(live as usize, Mlp::memory_bytes_slot_rows(&spec, &rows), "Mlp rows {spec:?}");
        drop(net);

        let before = snapshot().live;
        let ens = Ensemble::new(&spec, 7, 32, 2, &mut rng);
        let live = snapshot().live - before;
        assert_eq!(live as usize, Ensemble::memory_bytes(&spec, 7, 32, 2), "Ensemble {spec:?}");
        drop(ens);

        let before = snapshot().live;
        let ens = Ensemble::with_slot_rows(&spec, 3, &rows, &mut rng);
        let live = snapshot().live - before;
        assert_eq!(
            live as usize,
            Ensemble::memory_bytes_slot_rows(&spec, 3, &rows),
            "Ensemble rows {spec:?}"
        );
        drop(ens);
    }
}

#[test]
fn mlp_hot_paths_allocate_nothing() {
    let mut rng = Rng::stream(2, "alloc.mlp");
    for spec in specs() {
        let (inp, out) = (spec.inputs, spec.outputs);
        let mut net = Mlp::new(&spec, 32, 3, &mut rng);
        let mut target = Mlp::new(&spec, 32, 1, &mut rng);
        let x: Vec<f32> = (0..32 * inp).map(|_| rng.range_f32(-1.0, 1.0)).collect();
        let dy: Vec<f32> = (0..32 * out).map(|_| rng.range_f32(-1.0, 1.0)).collect();
        let mut dx = vec![0.0f32; 32 * inp];
        let cfg = AdamConfig::new(1e-3).weight_decay(1e-4);
        net.set_layer_l2(0, 1e-4);
        let (_, n) = count(|| {
            for &rows in &[1usize, 7, 32] {
                net.zero_grad();
                net.forward(0, &x[..rows * inp], rows);
                net.input_mut(1, rows).copy_from_slice(&x[..rows * inp]);
                net.forward_staged(1, rows);
                let _ = net.output(1)[0];
                net.backward(1, &dy[..rows * out], Some(&mut dx[..rows * inp]), true);
                net.backward(0, &dy[..rows * out], None, true);
                net.backward(0, &dy[..rows * out], Some(&mut dx[..rows * inp]), false);
                net.backward_add(0, &dy[..rows * out], &mut dx[..rows * inp], true);
                net.adam_step(&cfg);
                target.forward(0, &x[..rows * inp], rows);
                target.polyak_from(&net, 0.005);
            }
            target.copy_params_from(&net);
            let _ = (net.digest(), net.l2_penalty(), net.state().len());
        });
        assert_eq!(n, 0, "Mlp {spec:?} allocated {n} times");
    }
}

#[test]
fn ensemble_hot_paths_allocate_nothing() {
    let mut rng = Rng::stream(3, "alloc.ensemble");
    for spec in specs() {
        let (inp, out) = (spec.inputs, spec.outputs);
        let e_n = 5;
        let rows = 40;
        let mut ens = Ensemble::new(&spec, e_n, rows, 2, &mut rng);
        let mut target = Ensemble::new(&spec, e_n, rows, 1, &mut rng);
        let x: Vec<f32> = (0..rows * inp).map(|_| rng.range_f32(-1.0, 1.0)).collect();
        let dy: Vec<f32> = (0..rows * out).map(|_| rng.range_f32(-1.0, 1.0)).collect();
        let route: Vec<u8> = (0..rows).map(|_| rng.index(e_n) as u8).collect();
        let mut y = vec![0.0f32; rows * out];
        let mut dx = vec![0.0f32; rows * inp];
        let cfg = AdamConfig::new(1e-3);
        for l in 0..spec.layers() {
            ens.set_layer_l2(l, 1e-4);
        }
        let (_, n) = count(|| {
            for &r in &[1usize, 13, rows] {
                ens.zero_grad();
                ens.forward_routed(0, &x[..r * inp], &route[..r], r, &mut y[..r * out]);
                ens.backward_routed(0, &dy[..r * out], Some(&mut dx[..r * inp]), true);
                ens.backward_routed(0, &dy[..r * out], None, true);
                ens.backward_routed(0, &dy[..r * out], Some(&mut dx[..r * inp]), false);
                ens.backward_routed_add(0, &dy[..r * out], &mut dx[..r * inp], false);
                ens.forward_member(r % e_n, 1, &x[..r * inp], r);
                ens.backward_routed(1, &dy[..r * out], Some(&mut dx[..r * inp]), true);
                ens.adam_step(&cfg);
                target.polyak_from(&ens, 0.005);
            }
            let _ = (ens.digest(), ens.l2_penalty(), ens.member_rows(0, 0));
        });
        assert_eq!(n, 0, "Ensemble {spec:?} allocated {n} times");
    }
}

#[test]
fn losses_allocate_nothing() {
    let mut rng = Rng::stream(4, "alloc.loss");
    let n = 256;
    let d = 30;
    let p: Vec<f32> = (0..n).map(|_| rng.range_f32(0.01, 0.99)).collect();
    let t: Vec<f32> = (0..n).map(|_| rng.range_f32(0.0, 1.0)).collect();
    let out: Vec<f32> = (0..n * 2 * d).map(|_| rng.range_f32(-3.0, 3.0)).collect();
    let tg: Vec<f32> = (0..n * d).map(|_| rng.range_f32(-1.0, 1.0)).collect();
    let (mx, mn) = (vec![0.5f32; d], vec![-10.0f32; d]);
    let mut g = vec![0.0f32; n];
    let mut gg = vec![0.0f32; n * 2 * d];
    let (s, k) = count(|| {
        loss::huber(&p, &t, &mut g)
            + loss::mse(&p, &t, &mut g)
            + loss::bce_with_logits(&p, &t, &mut g)
            + loss::bce(&p, &t, &mut g)
            + loss::gaussian_nll(&out, &tg, d, &mx, &mn, &mut gg)
    });
    assert!(s.is_finite());
    assert_eq!(k, 0, "losses allocated {k} times");
}
