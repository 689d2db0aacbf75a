//! Gradient checks of the neural core against central finite differences in `f64`.
//!
//! Each check evaluates the network (or loss) with an independent `f64` reference written
//! here, on the `f32` parameters cast to `f64`, differentiates that reference by central
//! differences, and compares with the kernel's `f32` analytic gradient. The comparison
//! ([`check`]) is per element: `|a − f| ≤ 1e-3 · (|f| + 0.01·max|f|)`, tight enough that a
//! doubled or dropped term fails (see `checker_rejects_wrong_gradients`).

// Index loops read like the formulas they check.
#![allow(clippy::needless_range_loop)]

use ites::math::Rng;
use ites::nn::loss;
use ites::nn::{Activation, AdamConfig, Ensemble, Init, Mlp, MlpSpec, OutAct};

#[path = "support/gradcheck.rs"]
mod gradcheck;
#[path = "support/values.rs"]
mod values;

use gradcheck::{
    central_differences, compare, max_abs, mlp_forward, relative_step, sigmoid64, softplus64_threshold20,
    to_f64,
};
use values::{bits, random_vec};

// ---------------------------------------------------------------------------------------
// The checker

/// Compares an analytic gradient with a numeric one (see the module docs).
fn check(analytic: &[f32], numeric: &[f64]) -> Result<f64, String> {
    compare(analytic, numeric, 0.01 * max_abs(numeric), 1e-3)
}

#[track_caller]
fn assert_grad(what: &str, analytic: &[f32], numeric: &[f64]) {
    gradcheck::assert_gradient(what, analytic, numeric, 0.01 * max_abs(numeric), 1e-3, 1e-6);
}

/// Central differences of `f` at `p` (in place, restored), step `1e-6·max(1, |p_i|)`.
fn fd(p: &mut [f64], f: impl FnMut(&[f64]) -> f64) -> Vec<f64> {
    central_differences(p, relative_step, f)
}

// ---------------------------------------------------------------------------------------
// The f64 reference

fn dot(a: &[f64], w: &[f32]) -> f64 {
    a.iter().zip(w).map(|(&a, &w)| a * w as f64).sum()
}

#[track_caller]
fn assert_close(what: &str, got: &[f32], want: &[f64], tol: f64) {
    assert_eq!(got.len(), want.len(), "{what}: lengths");
    for (i, (&g, &w)) in got.iter().zip(want).enumerate() {
        assert!((g as f64 - w).abs() <= tol * (1.0 + w.abs()), "{what}[{i}]: {g} vs reference {w}");
    }
}

// ---------------------------------------------------------------------------------------
// MLPs

const HIDDEN: [Activation; 5] =
    [Activation::Relu, Activation::Tanh, Activation::Sigmoid, Activation::Swish, Activation::Identity];

fn out_acts() -> [OutAct; 3] {
    [OutAct::Identity, OutAct::ScaledTanh(vec![1.5, 0.5, 3.0]), OutAct::Sigmoid]
}

/// Parameter and input gradients of a 5→7→6→3 MLP for one activation pair.
fn mlp_case(hidden: Activation, out: OutAct, init: Init, seed: u64) {
    let spec = MlpSpec::new(5, &[7, 6], 3).hidden_act(hidden).out_act(out).init(init);
    let what = format!("{hidden:?}/{:?}/{init:?}", spec.out_act);
    let mut rng = Rng::stream(seed, "gradcheck.mlp");
    let mut net = Mlp::new(&spec, 8, 2, &mut rng);
    // Biases are 0 under TruncatedNormal; give them values so their gradients are generic.
    if init == Init::TruncatedNormal {
        for l in 0..spec.layers() {
            let (i, o) = spec.layer_dims(l);
            let _ = i;
            let off: usize =
                (0..l).map(|j| spec.layer_dims(j)).map(|(a, b)| a * b + b).sum::<usize>() + i * o;
            for v in &mut net.params_mut()[off..off + o] {
                *v = rng.range_f32(-0.3, 0.3);
            }
        }
    }
    let n = 4;
    let x = random_vec(&mut rng, n * 5, -2.0, 2.0);
    let w = random_vec(&mut rng, n * 3, -1.0, 1.0);
    let y = net.forward(1, &x, n).to_vec();
    let p64 = to_f64(net.params());
    let x64 = to_f64(&x);
    assert_close(&format!("{what} forward"), &y, &mlp_forward(&spec, &p64, &x64, n), 1e-5);

    let mut dx = vec![0.0f32; n * 5];
    net.zero_grad();
    net.backward(1, &w, Some(&mut dx), true);

    let mut p = p64.clone();
    let num_p = fd(&mut p, |p| dot(&mlp_forward(&spec, p, &x64, n), &w));
    assert_grad(&format!("{what} params"), net.grads(), &num_p);
    let mut xv = x64.clone();
    let num_x = fd(&mut xv, |xv| dot(&mlp_forward(&spec, &p64, xv, n), &w));
    assert_grad(&format!("{what} input"), &dx, &num_x);
}

#[test]
fn mlp_gradients_every_activation_pair() {
    let mut seed = 1;
    for h in HIDDEN {
        for o in out_acts() {
            for init in [Init::TorchDefault, Init::TruncatedNormal] {
                mlp_case(h, o.clone(), init, seed);
                seed += 1;
            }
        }
    }
}

#[test]
fn linear_only_network() {
    // No hidden layer: one linear layer with a scaled tanh.
    let spec = MlpSpec::new(4, &[], 2).out_act(OutAct::ScaledTanh(vec![2.0, 0.7]));
    let mut rng = Rng::stream(7, "gradcheck.linear");
    let mut net = Mlp::new(&spec, 3, 1, &mut rng);
    let x = random_vec(&mut rng, 12, -1.0, 1.0);
    let w = random_vec(&mut rng, 6, -1.0, 1.0);
    net.forward(0, &x, 3);
    let mut dx = vec![0.0; 12];
    net.backward(0, &w, Some(&mut dx), true);
    let (p64, x64) = (to_f64(net.params()), to_f64(&x));
    let num_p = fd(&mut p64.clone(), |p| dot(&mlp_forward(&spec, p, &x64, 3), &w));
    assert_grad("linear params", net.grads(), &num_p);
    let num_x = fd(&mut x64.clone(), |xv| dot(&mlp_forward(&spec, &p64, xv, 3), &w));
    assert_grad("linear input", &dx, &num_x);
}

#[test]
fn backward_modes_compute_only_what_is_asked_and_agree() {
    let spec = MlpSpec::new(5, &[7, 6], 3).hidden_act(Activation::Swish);
    let mut rng = Rng::stream(3, "gradcheck.modes");
    let mut net = Mlp::new(&spec, 6, 1, &mut rng);
    let x = random_vec(&mut rng, 30, -1.0, 1.0);
    let w = random_vec(&mut rng, 18, -1.0, 1.0);
    net.forward(0, &x, 6);
    let mut dx_full = vec![0.0; 30];
    net.backward(0, &w, Some(&mut dx_full), true);
    let g_full = net.grads().to_vec();

    // Input gradient only: gradients untouched, same dx bits.
    net.zero_grad();
    let mut dx = vec![0.0; 30];
    net.backward(0, &w, Some(&mut dx), false);
    assert!(net.grads().iter().all(|&g| g == 0.0));
    assert_eq!(dx, dx_full);

    // Parameter gradients only: same bits.
    net.backward(0, &w, None, true);
    assert_eq!(net.grads(), &g_full[..]);

    // Gradients accumulate over calls (the kernels' chains start from the current value, so
    // this is 2g up to rounding, not bit for bit).
    net.backward(0, &w, None, true);
    for (a, b) in net.grads().iter().zip(&g_full) {
        assert!((a - 2.0 * b).abs() <= 1e-6 * (1.0 + b.abs()), "{a} vs 2 × {b}");
    }

    // backward_add adds to dx.
    let mut dxa = vec![1.0f32; 30];
    net.backward_add(0, &w, &mut dxa, false);
    for (a, b) in dxa.iter().zip(&dx_full) {
        assert!((a - (1.0 + b)).abs() <= 1e-6, "{a} vs 1 + {b}");
    }
}

#[test]
fn chain_through_slots_reaches_first_network_and_input() {
    // c = net1(net2(net1(x))), net1 called twice in two slots.
    let s1 = MlpSpec::new(4, &[6], 3)
        .hidden_act(Activation::Tanh)
        .out_act(OutAct::ScaledTanh(vec![1.0, 2.0, 0.5]));
    let s2 = MlpSpec::new(3, &[5], 4).hidden_act(Activation::Swish).init(Init::TruncatedNormal);
    let mut rng = Rng::stream(11, "gradcheck.chain");
    let mut n1 = Mlp::new(&s1, 5, 2, &mut rng);
    let mut n2 = Mlp::new(&s2, 5, 1, &mut rng);
    for v in n2.params_mut().iter_mut() {
        *v += 0.05; // non-zero biases
    }
    let n = 5;
    let x = random_vec(&mut rng, n * 4, -1.5, 1.5);
    let w = random_vec(&mut rng, n * 3, -1.0, 1.0);
    let a = n1.forward(0, &x, n).to_vec();
    let b = n2.forward(0, &a, n).to_vec();
    let c = n1.forward(1, &b, n).to_vec();

    n1.zero_grad();
    n2.zero_grad();
    let mut db = vec![0.0; n * 4];
    n1.backward(1, &w, Some(&mut db), true);
    let mut da = vec![0.0; n * 3];
    n2.backward(0, &db, Some(&mut da), true);
    let mut dx = vec![0.0; n * 4];
    n1.backward(0, &da, Some(&mut dx), true);

    let (p1, p2, x64) = (to_f64(n1.params()), to_f64(n2.params()), to_f64(&x));
    let chain = |p1: &[f64], p2: &[f64], x: &[f64]| {
        let a = mlp_forward(&s1, p1, x, n);
        let b = mlp_forward(&s2, p2, &a, n);
        mlp_forward(&s1, p1, &b, n)
    };
    assert_close("chain output", &c, &chain(&p1, &p2, &x64), 1e-5);
    let num1 = fd(&mut p1.clone(), |p| dot(&chain(p, &p2, &x64), &w));
    assert_grad("chain net1 params (two uses)", n1.grads(), &num1);
    let num2 = fd(&mut p2.clone(), |p| dot(&chain(&p1, p, &x64), &w));
    assert_grad("chain net2 params", n2.grads(), &num2);
    let numx = fd(&mut x64.clone(), |xv| dot(&chain(&p1, &p2, xv), &w));
    assert_grad("chain input", &dx, &numx);
}

// ---------------------------------------------------------------------------------------
// Ensemble

#[test]
fn ensemble_routing_gradients_only_for_routed_members() {
    let spec = MlpSpec::new(4, &[6, 5], 3).hidden_act(Activation::Swish).init(Init::TruncatedNormal);
    let mut rng = Rng::stream(5, "gradcheck.ensemble");
    let e_n = 3;
    let mut ens = Ensemble::new(&spec, e_n, 16, 2, &mut rng);
    for v in ens.params_mut().iter_mut() {
        *v += rng.range_f32(-0.1, 0.1);
    }
    let n = 9;
    let route: Vec<u8> = vec![2, 0, 0, 2, 2, 0, 2, 0, 0]; // member 1 gets nothing
    let x = random_vec(&mut rng, n * 4, -1.5, 1.5);
    let w = random_vec(&mut rng, n * 3, -1.0, 1.0);
    let mut y = vec![0.0; n * 3];
    ens.forward_routed(1, &x, &route, n, &mut y);
    assert_eq!([ens.member_rows(1, 0), ens.member_rows(1, 1), ens.member_rows(1, 2)], [5, 0, 4]);

    let np = ens.member_param_count();
    let p64 = to_f64(ens.params());
    let x64 = to_f64(&x);
    let routed = |p: &[f64], xv: &[f64]| {
        let mut out = vec![0.0; n * 3];
        for r in 0..n {
            let e = route[r] as usize;
            let yr = mlp_forward(&spec, &p[e * np..(e + 1) * np], &xv[r * 4..(r + 1) * 4], 1);
            out[r * 3..(r + 1) * 3].copy_from_slice(&yr);
        }
        out
    };
    assert_close("routed output", &y, &routed(&p64, &x64), 1e-5);

    ens.zero_grad();
    let mut dx = vec![0.0; n * 4];
    ens.backward_routed(1, &w, Some(&mut dx), true);
    assert!(ens.member_grads(1).iter().all(|&g| g == 0.0), "unrouted member got gradients");
    let num = fd(&mut p64.clone(), |p| dot(&routed(p, &x64), &w));
    for e in [0, 2] {
        assert_grad(&format!("member {e} params"), ens.member_grads(e), &num[e * np..(e + 1) * np]);
    }
    assert!(num[np..2 * np].iter().all(|&g| g == 0.0));
    let numx = fd(&mut x64.clone(), |xv| dot(&routed(&p64, xv), &w));
    assert_grad("routed input", &dx, &numx);

    // Routing changes no bits: each row equals the member's own forward pass of that row.
    for e in [0usize, 2] {
        let ye = ens.forward_member(e, 0, &x, n).to_vec();
        for r in (0..n).filter(|&r| route[r] as usize == e) {
            assert_eq!(&ye[r * 3..(r + 1) * 3], &y[r * 3..(r + 1) * 3], "row {r}");
        }
    }
    // backward after forward_member: only that member.
    ens.zero_grad();
    ens.forward_member(1, 0, &x, n);
    ens.backward_routed(0, &w, None, true);
    assert!(ens.member_grads(0).iter().chain(ens.member_grads(2)).all(|&g| g == 0.0));
    let num1 = fd(&mut p64[np..2 * np].to_vec(), |p| dot(&mlp_forward(&spec, p, &x64, n), &w));
    assert_grad("forward_member backward", ens.member_grads(1), &num1);
}

#[test]
fn world_model_loss_per_member_with_layer_decay() {
    // E members, each with its own minibatch (member = row / rows_per_member), loss
    // Σ_e NLL_e + Σ_l wd_l‖W_l‖²/2; the decay's gradient is applied by Adam, so the analytic
    // gradient here is grads + wd_l·W (weights only).
    let d = 2;
    let spec = MlpSpec::new(3, &[5, 4], 2 * d).hidden_act(Activation::Swish).init(Init::TruncatedNormal);
    let mut rng = Rng::stream(9, "gradcheck.wm");
    let (e_n, per) = (2usize, 3usize);
    let mut ens = Ensemble::new(&spec, e_n, e_n * per, 1, &mut rng);
    let wd = [2.5e-2f32, 5e-2, 7.5e-2];
    for (l, &c) in wd.iter().enumerate() {
        ens.set_layer_l2(l, c);
    }
    let n = e_n * per;
    let route: Vec<u8> = (0..n).map(|r| (r / per) as u8).collect();
    let x = random_vec(&mut rng, n * 3, -1.0, 1.0);
    let t = random_vec(&mut rng, n * d, -0.5, 0.5);
    let (max_lv, min_lv) = (vec![0.5f32; d], vec![-10.0f32; d]);
    let mut y = vec![0.0; n * 2 * d];
    ens.forward_routed(0, &x, &route, n, &mut y);
    let mut g = vec![0.0; n * 2 * d];
    let mut total = 0.0;
    for e in 0..e_n {
        let rows = e * per..(e + 1) * per;
        let out = &y[rows.start * 2 * d..rows.end * 2 * d];
        let tg = &t[rows.start * d..rows.end * d];
        total +=
            loss::gaussian_nll(out, tg, d, &max_lv, &min_lv, &mut g[rows.start * 2 * d..rows.end * 2 * d]);
    }
    total += ens.l2_penalty();
    ens.zero_grad();
    ens.backward_routed(0, &g, None, true);

    let np = ens.member_param_count();
    let params = ens.params().to_vec();
    let mut analytic = ens.grads().to_vec();
    let mut off = 0;
    let mut weight_mask = vec![None; np];
    for (l, &c) in wd.iter().enumerate() {
        let (i, o) = spec.layer_dims(l);
        for m in &mut weight_mask[off..off + i * o] {
            *m = Some(c);
        }
        off += i * o + o;
    }
    for e in 0..e_n {
        for j in 0..np {
            if let Some(c) = weight_mask[j] {
                analytic[e * np + j] += c * params[e * np + j];
            }
        }
    }
    let x64 = to_f64(&x);
    let wm_loss = |p: &[f64]| {
        let mut s = 0.0;
        for e in 0..e_n {
            let pe = &p[e * np..(e + 1) * np];
            let out = mlp_forward(&spec, pe, &x64[e * per * 3..(e + 1) * per * 3], per);
            s += nll64(&out, &to_f64(&t[e * per * d..(e + 1) * per * d]), d, 0.5, -10.0);
            for j in 0..np {
                if let Some(c) = weight_mask[j] {
                    s += c as f64 * pe[j] * pe[j] / 2.0;
                }
            }
        }
        s
    };
    let p64 = to_f64(&params);
    let want = wm_loss(&p64);
    assert!((total as f64 - want).abs() <= 1e-5 * (1.0 + want.abs()), "loss {total} vs {want}");
    let num = fd(&mut p64.clone(), wm_loss);
    assert_grad("world-model loss", &analytic, &num);
}

// ---------------------------------------------------------------------------------------
// Untransposed weight copies

/// The parameter changes a network goes through: an Adam step, writes through the
/// parameters, a Polyak update, a copy from another network, and a restored state.
const CHANGES: [&str; 5] = ["adam_step", "params_mut", "polyak_from", "copy_params_from", "state_mut"];

/// An `Ensemble` keeping an untransposed weight copy gives, after every kind of parameter
/// change and without any explicit refresh, the input-gradient bits of a fresh ensemble
/// (without the copy) holding the same parameters, in full and head-only passes.
#[test]
fn ensemble_untransposed_copy_follows_every_parameter_change() {
    let spec = MlpSpec::new(5, &[9, 7], 6).hidden_act(Activation::Swish).init(Init::TruncatedNormal);
    let mut rng = Rng::stream(31, "gradcheck.untransposed.ensemble");
    let (e_n, n, cols) = (3, 11, 2);
    let mut ens = Ensemble::new(&spec, e_n, n, 2, &mut rng).with_untransposed_weights();
    let other = Ensemble::new(&spec, e_n, n, 1, &mut rng);
    let x = random_vec(&mut rng, n * 5, -1.0, 1.0);
    let dy_head = random_vec(&mut rng, n * cols, -1.0, 1.0);
    // The head's dy padded with zeros to all outputs.
    let mut dy = vec![0.0f32; n * 6];
    for r in 0..n {
        dy[r * 6..r * 6 + cols].copy_from_slice(&dy_head[r * cols..(r + 1) * cols]);
    }
    let route: Vec<u8> = (0..n).map(|r| (r % e_n) as u8).collect();
    let input_grads = |e: &mut Ensemble| -> (Vec<u32>, Vec<u32>) {
        let mut y = vec![0.0; n * 6];
        e.forward_routed(0, &x, &route, n, &mut y);
        let mut dx = vec![0.0; n * 5];
        e.backward_routed(0, &dy, Some(&mut dx), false);
        let mut yh = vec![0.0; n * cols];
        e.forward_routed_head(1, &x, &route, n, cols, &mut yh);
        let mut dxh = vec![0.0; n * 5];
        e.backward_routed(1, &dy_head, Some(&mut dxh), false);
        (bits(&dx), bits(&dxh))
    };
    let fresh_input_grad = |params: &[f32]| -> Vec<u32> {
        let mut f = Ensemble::new(&spec, e_n, n, 1, &mut Rng::stream(0, "unused"));
        f.params_mut().copy_from_slice(params);
        let mut y = vec![0.0; n * 6];
        f.forward_routed(0, &x, &route, n, &mut y);
        let mut dx = vec![0.0; n * 5];
        f.backward_routed(0, &dy, Some(&mut dx), false);
        bits(&dx)
    };
    let mut before = input_grads(&mut ens);
    assert_eq!(before.0, fresh_input_grad(ens.params()), "before any change");
    assert_eq!(before.1, before.0, "head-only pass");
    for change in CHANGES {
        match change {
            "adam_step" => {
                let mut y = vec![0.0; n * 6];
                ens.forward_routed(0, &x, &route, n, &mut y);
                ens.backward_routed_set_grads(0, &dy);
                ens.adam_step(&AdamConfig::new(1e-2));
            }
            "params_mut" => ens.member_params_mut(1).iter_mut().for_each(|v| *v *= 0.9),
            "polyak_from" => ens.polyak_from(&other, 0.3),
            "copy_params_from" => ens.copy_params_from(&other),
            "state_mut" => {
                let mut st = ens.state().to_vec();
                st.iter_mut().for_each(|v| *v *= 1.1);
                ens.state_mut().copy_from_slice(&st);
            }
            _ => unreachable!(),
        }
        let now = input_grads(&mut ens);
        assert_ne!(now.0, before.0, "{change}: the input gradient should change");
        assert_eq!(now.0, fresh_input_grad(ens.params()), "{change}: full pass");
        assert_eq!(now.1, now.0, "{change}: head-only pass");
        before = now;
    }
}

/// The same for an `Mlp` keeping an untransposed weight copy.
#[test]
fn mlp_untransposed_copy_follows_every_parameter_change() {
    let spec = MlpSpec::new(5, &[9, 7], 3).hidden_act(Activation::Tanh);
    let mut rng = Rng::stream(37, "gradcheck.untransposed.mlp");
    let n = 6;
    let mut net = Mlp::new(&spec, n, 1, &mut rng).with_untransposed_weights();
    let other = Mlp::new(&spec, n, 1, &mut rng);
    let x = random_vec(&mut rng, n * 5, -1.0, 1.0);
    let dy = random_vec(&mut rng, n * 3, -1.0, 1.0);
    let input_grad = |m: &mut Mlp| -> Vec<u32> {
        m.forward(0, &x, n);
        let mut dx = vec![0.0; n * 5];
        m.backward(0, &dy, Some(&mut dx), false);
        bits(&dx)
    };
    let fresh_input_grad = |params: &[f32]| -> Vec<u32> {
        let mut f = Mlp::new(&spec, n, 1, &mut Rng::stream(0, "unused"));
        f.params_mut().copy_from_slice(params);
        input_grad(&mut f)
    };
    let mut before = input_grad(&mut net);
    assert_eq!(before, fresh_input_grad(net.params()), "before any change");
    for change in CHANGES {
        match change {
            "adam_step" => {
                net.forward(0, &x, n);
                net.backward(0, &dy, None, true);
                net.adam_step(&AdamConfig::new(1e-2));
            }
            "params_mut" => net.params_mut().iter_mut().for_each(|v| *v *= 0.9),
            "polyak_from" => net.polyak_from(&other, 0.3),
            "copy_params_from" => net.copy_params_from(&other),
            "state_mut" => {
                let mut st = net.state().to_vec();
                st.iter_mut().for_each(|v| *v *= 1.1);
                net.state_mut().copy_from_slice(&st);
            }
            _ => unreachable!(),
        }
        let now = input_grad(&mut net);
        assert_ne!(now, before, "{change}: the input gradient should change");
        assert_eq!(now, fresh_input_grad(net.params()), "{change}: full pass");
        before = now;
    }
}

// ---------------------------------------------------------------------------------------
// Losses

fn nll64(out: &[f64], t: &[f64], d: usize, max_lv: f64, min_lv: f64) -> f64 {
    let n = t.len() / d;
    let mut s = 0.0;
    for r in 0..n {
        for j in 0..d {
            let mu = out[r * 2 * d + j];
            let raw = out[r * 2 * d + d + j];
            let lv = max_lv - softplus64_threshold20(max_lv - raw);
            let lv = min_lv + softplus64_threshold20(lv - min_lv);
            s += (mu - t[r * d + j]).powi(2) * libm::exp(-lv) + lv;
        }
    }
    s / (n * d) as f64
}

fn loss_case(
    what: &str,
    pred: &[f32],
    target: &[f32],
    f32_loss: impl Fn(&[f32], &[f32], &mut [f32]) -> f32,
    f64_loss: impl Fn(&[f64], &[f64]) -> f64,
) {
    let mut g = vec![0.0; pred.len()];
    let l = f32_loss(pred, target, &mut g);
    let (p64, t64) = (to_f64(pred), to_f64(target));
    let want = f64_loss(&p64, &t64);
    assert!((l as f64 - want).abs() <= 1e-5 * (1.0 + want.abs()), "{what}: loss {l} vs reference {want}");
    let num = fd(&mut p64.clone(), |p| f64_loss(p, &t64));
    assert_grad(what, &g, &num);
}

#[test]
fn losses_match_finite_differences() {
    let mut rng = Rng::stream(13, "gradcheck.loss");
    let n = 40;
    // Huber: differences on both sides of |d| = 1, away from the kink.
    let t = random_vec(&mut rng, n, -1.0, 1.0);
    let p: Vec<f32> = t
        .iter()
        .map(|&t| {
            let mut d = rng.range_f32(-3.0, 3.0);
            if (d.abs() - 1.0).abs() < 0.01 {
                d *= 1.1;
            }
            t + d
        })
        .collect();
    loss_case("huber", &p, &t, loss::huber, |p, t| {
        p.iter()
            .zip(t)
            .map(|(p, t)| {
                let d = p - t;
                if d.abs() < 1.0 { 0.5 * d * d } else { d.abs() - 0.5 }
            })
            .sum::<f64>()
            / p.len() as f64
    });
    loss_case("mse", &p, &t, loss::mse, |p, t| {
        p.iter().zip(t).map(|(p, t)| (p - t).powi(2)).sum::<f64>() / p.len() as f64
    });
    // BCE on logits, including large |x|, soft and hard targets.
    let x = random_vec(&mut rng, n, -12.0, 12.0);
    let y: Vec<f32> = (0..n).map(|i| if i % 3 == 0 { rng.uniform_f32() } else { (i % 2) as f32 }).collect();
    loss_case("bce_with_logits", &x, &y, loss::bce_with_logits, |x, y| {
        x.iter()
            .zip(y)
            .map(|(&x, &y)| -(y * libm::log(sigmoid64(x)) + (1.0 - y) * libm::log(1.0 - sigmoid64(x))))
            .sum::<f64>()
            / x.len() as f64
    });
    let pr = random_vec(&mut rng, n, 0.05, 0.95);
    loss_case("bce", &pr, &y, loss::bce, |p, y| {
        p.iter().zip(y).map(|(&p, &y)| -(y * libm::log(p) + (1.0 - y) * libm::log(1.0 - p))).sum::<f64>()
            / p.len() as f64
    });
    // Gaussian NLL: raw log-variances across both soft bounds (and past softplus's
    // threshold at raw < max_lv − 20), away from that threshold's step.
    let d = 4;
    let rows = 10;
    let mut out = vec![0.0f32; rows * 2 * d];
    for r in 0..rows {
        for j in 0..d {
            out[r * 2 * d + j] = rng.range_f32(-1.0, 1.0);
            let raw = loop {
                let v = rng.range_f32(-25.0, 4.0);
                if (v + 19.5).abs() > 0.05 {
                    break v;
                }
            };
            out[r * 2 * d + d + j] = raw;
        }
    }
    let tg = random_vec(&mut rng, rows * d, -1.0, 1.0);
    let (mx, mn) = (vec![0.5f32; d], vec![-10.0f32; d]);
    loss_case(
        "gaussian_nll",
        &out,
        &tg,
        |o, t, g| loss::gaussian_nll(o, t, d, &mx, &mn, g),
        |o, t| nll64(o, t, d, 0.5, -10.0),
    );
}

// ---------------------------------------------------------------------------------------
// The checker itself

#[test]
fn checker_rejects_wrong_gradients() {
    let spec = MlpSpec::new(5, &[7, 6], 3).hidden_act(Activation::Tanh);
    let mut rng = Rng::stream(17, "gradcheck.negative");
    let mut net = Mlp::new(&spec, 4, 1, &mut rng);
    let x = random_vec(&mut rng, 20, -1.0, 1.0);
    let w = random_vec(&mut rng, 12, -1.0, 1.0);
    net.forward(0, &x, 4);
    net.backward(0, &w, None, true);
    let (p64, x64) = (to_f64(net.params()), to_f64(&x));
    let num = fd(&mut p64.clone(), |p| dot(&mlp_forward(&spec, p, &x64, 4), &w));
    let good = net.grads().to_vec();
    assert!(check(&good, &num).is_ok());
    // A doubled gradient fails.
    let doubled: Vec<f32> = good.iter().map(|g| 2.0 * g).collect();
    assert!(check(&doubled, &num).is_err());
    // A doubled term (one layer's gradient doubled) fails.
    let mut one_layer = good.clone();
    let (i0, o0) = spec.layer_dims(0);
    for g in &mut one_layer[..i0 * o0] {
        *g *= 2.0;
    }
    assert!(check(&one_layer, &num).is_err());
    // A dropped term (the last layer's bias gradient) fails.
    let mut dropped = good.clone();
    let nlast = dropped.len();
    for g in &mut dropped[nlast - 3..] {
        *g = 0.0;
    }
    assert!(check(&dropped, &num).is_err());
    // The NLL gradient without its mean(lv) term fails.
    let d = 2;
    let out = random_vec(&mut rng, 8 * d, -1.0, 1.0);
    let tg = random_vec(&mut rng, 4 * d, -1.0, 1.0);
    let mut g = vec![0.0; out.len()];
    loss::gaussian_nll(&out, &tg, d, &[0.5; 2], &[-10.0; 2], &mut g);
    let t64 = to_f64(&tg);
    let without_lv = |o: &[f64]| {
        let mut s = 0.0;
        for r in 0..4 {
            for j in 0..d {
                let raw = o[r * 2 * d + d + j];
                let lv = 0.5 - softplus64_threshold20(0.5 - raw);
                let lv = -10.0 + softplus64_threshold20(lv + 10.0);
                s += (o[r * 2 * d + j] - t64[r * d + j]).powi(2) * libm::exp(-lv);
            }
        }
        s / (4 * d) as f64
    };
    let num = fd(&mut to_f64(&out), without_lv);
    assert!(check(&g, &num).is_err());
}

// ---------------------------------------------------------------------------------------
// Adam and Polyak

/// PyTorch's Adam in f64 for one parameter vector.
struct RefAdam {
    m: Vec<f64>,
    v: Vec<f64>,
    t: i32,
}

impl RefAdam {
    fn step(&mut self, cfg: &AdamConfig, p: &mut [f64], g: &[f64]) {
        self.t += 1;
        let bc1 = 1.0 - cfg.beta1.powi(self.t);
        let bc2 = 1.0 - cfg.beta2.powi(self.t);
        for i in 0..p.len() {
            let gi = g[i] + cfg.weight_decay * p[i];
            self.m[i] = cfg.beta1 * self.m[i] + (1.0 - cfg.beta1) * gi;
            self.v[i] = cfg.beta2 * self.v[i] + (1.0 - cfg.beta2) * gi * gi;
            let denom = self.v[i].sqrt() / bc2.sqrt() + cfg.eps;
            p[i] -= cfg.lr / bc1 * self.m[i] / denom;
        }
    }
}

#[test]
fn adam_matches_pytorch_formula() {
    let spec = MlpSpec::new(3, &[4], 2);
    let mut rng = Rng::stream(19, "gradcheck.adam");
    let mut net = Mlp::new(&spec, 1, 1, &mut rng);
    let l2 = 0.3f32;
    net.set_layer_l2(0, l2);
    let cfg = AdamConfig::new(1e-2).weight_decay(0.05);
    let np = net.param_count();
    let (i0, o0) = spec.layer_dims(0);
    let mut rp = to_f64(net.params());
    let mut ra = RefAdam { m: vec![0.0; np], v: vec![0.0; np], t: 0 };
    for step in 0..4 {
        let g: Vec<f32> =
            (0..np).map(|_| rng.range_f32(-1.0, 1.0) * if step == 2 { 1e-3 } else { 1.0 }).collect();
        net.grads_mut().copy_from_slice(&g);
        // The reference sees the layer-0 weight decay as part of the gradient.
        let g64: Vec<f64> =
            (0..np).map(|j| g[j] as f64 + if j < i0 * o0 { l2 as f64 * rp[j] } else { 0.0 }).collect();
        let before = net.params().to_vec();
        let rbefore = rp.clone();
        net.adam_step(&cfg);
        ra.step(&cfg, &mut rp, &g64);
        assert_eq!(net.adam_steps(), step + 1);
        for j in 0..np {
            let got = net.params()[j] as f64 - before[j] as f64;
            let want = rp[j] - rbefore[j];
            let ulp = (before[j].abs() as f64).max(1e-3) * 2f64.powi(-22);
            assert!(
                (got - want).abs() <= 1e-4 * want.abs() + ulp,
                "step {step} param {j}: Δ {got} vs {want}"
            );
            // Keep the reference on the kernel's parameters so errors do not compound.
            rp[j] = net.params()[j] as f64;
        }
        let st = net.state();
        for j in 0..np {
            assert!((st[np + j] as f64 - ra.m[j]).abs() <= 1e-5 * ra.m[j].abs() + 1e-9, "m[{j}]");
            assert!((st[2 * np + j] as f64 - ra.v[j]).abs() <= 1e-5 * ra.v[j].abs() + 1e-12, "v[{j}]");
        }
    }
}

#[test]
fn layer_l2_is_weights_only_and_equals_gradient_of_penalty() {
    let spec = MlpSpec::new(3, &[4], 2);
    let mut rng = Rng::stream(23, "gradcheck.l2");
    let mut a = Mlp::new(&spec, 1, 1, &mut rng);
    let mut b = a.clone();
    a.set_layer_l2(1, 0.7);
    let g = random_vec(&mut rng, a.param_count(), -1.0, 1.0);
    a.grads_mut().copy_from_slice(&g);
    // b gets the penalty's gradient by hand, on layer 1's weights only.
    let (i0, o0) = spec.layer_dims(0);
    let (i1, o1) = spec.layer_dims(1);
    let w1 = i0 * o0 + o0..i0 * o0 + o0 + i1 * o1;
    b.grads_mut().copy_from_slice(&g);
    for j in w1.clone() {
        let th = b.params()[j];
        b.grads_mut()[j] += 0.7 * th;
    }
    // The penalty value and its finite-difference gradient.
    let p64 = to_f64(a.params());
    let pen = |p: &[f64]| p[w1.clone()].iter().map(|w| 0.7f32 as f64 * w * w / 2.0).sum::<f64>();
    assert!((a.l2_penalty() as f64 - pen(&p64)).abs() < 1e-6);
    let num = fd(&mut p64.clone(), pen);
    let analytic: Vec<f32> =
        (0..a.param_count()).map(|j| if w1.contains(&j) { 0.7 * a.params()[j] } else { 0.0 }).collect();
    assert_grad("l2 penalty", &analytic, &num);
    let cfg = AdamConfig::new(1e-3);
    a.adam_step(&cfg);
    b.adam_step(&cfg);
    assert_eq!(a.params(), b.params());
}

#[test]
fn polyak_and_copy() {
    let spec = MlpSpec::new(3, &[5], 2);
    let mut rng = Rng::stream(29, "gradcheck.polyak");
    let online = Mlp::new(&spec, 1, 1, &mut rng);
    let mut target = Mlp::new(&spec, 1, 1, &mut rng);
    assert_ne!(online.digest(), target.digest());
    let before = target.params().to_vec();
    let tau = 0.005;
    target.polyak_from(&online, tau);
    for j in 0..before.len() {
        let want = tau * online.params()[j] as f64 + (1.0 - tau) * before[j] as f64;
        let got = target.params()[j] as f64;
        assert!((got - want).abs() <= 2.5e-7 * want.abs().max(1e-3), "param {j}: {got} vs {want}");
        assert_ne!(target.params()[j], before[j]);
    }
    let t2 = target.params().to_vec();
    target.polyak_from(&online, 0.0);
    assert_eq!(target.params(), &t2[..]);
    target.polyak_from(&online, 1.0);
    assert_eq!(target.params(), online.params());
    assert_eq!(target.digest(), online.digest());

    let mut other = Mlp::new(&spec, 1, 1, &mut rng);
    other.copy_params_from(&online);
    assert_eq!(other.digest(), online.digest());

    // Ensembles too.
    let eo = Ensemble::new(&spec, 3, 2, 1, &mut rng);
    let mut et = Ensemble::new(&spec, 3, 2, 1, &mut rng);
    let eb = et.params().to_vec();
    et.polyak_from(&eo, tau);
    for j in 0..eb.len() {
        let want = tau * eo.params()[j] as f64 + (1.0 - tau) * eb[j] as f64;
        assert!((et.params()[j] as f64 - want).abs() <= 2.5e-7 * want.abs().max(1e-3));
    }
}
