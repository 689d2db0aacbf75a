//! Imagined safety (docs/reference-notes.md#imagined-safety): roll the current controller out through the world
//! model for H steps and score the last imagined state with the cost model, with the
//! gradient of `β·mean S` flowing through every world-model and actor call (and the subgoal
//! chain) into the actor's parameters only.
//!
//! ```text
//! ŝ₀ = s, ĝ₀ = sg
//! for h < H:  â_h = π(clean(ŝ_h), ĝ_h)
//!             ŝ_{h+1} = ŝ_h + μ_e(norm([ŝ_h, â_h]))      (e: a fresh elite per row and step)
//!             ĝ_{h+1} = φ(ŝ_h) + ĝ_h − φ(ŝ_{h+1})
//! S = CM(φ(ŝ_H), ŝ_H)
//! ```
//!
//! The actor's activation slots `slot_base .. slot_base + H` and the world model's slots
//! `0 .. H` hold the chain's activations for the backward pass.

use super::cost_model::CostModel;
use super::view::ControllerView;
use super::world_model::WorldModel;
use crate::math::Rng;
use crate::nn::Mlp;

/// How the rollout's first actor call `â₀ = π(clean(ŝ₀), ĝ₀)` is made.
#[derive(Clone, Copy, Debug)]
pub enum FirstStep<'a> {
    /// Computed here, in the actor's slot `slot_base`.
    Fresh,
    /// Already computed by the caller in the actor's slot 0 for exactly these rows (the
    /// controller's TD3 actor loss evaluates the same `π(clean(s), sg)`): reused, and `da`
    /// (the caller's own dL/dâ₀) is added to the rollout's dL/dâ₀ so that one backward pass
    /// through slot 0 carries both.
    Shared {
        /// The caller's dL/dâ₀, `n × act`.
        da: &'a [f32],
    },
}

/// Buffers of one imagined rollout of up to `h_max` steps of `n_max` rows.
#[derive(Clone, Debug)]
pub struct Imagination {
    obs: usize,
    goal: usize,
    act: usize,
    h_max: usize,
    n_max: usize,
    phi: Vec<usize>,
    view: ControllerView,
    /// States ŝ_0 … ŝ_H, each `n × obs`.
    s: Vec<f32>,
    /// Subgoals ĝ_0 … ĝ_H, each `n × goal`.
    g: Vec<f32>,
    /// Actions â_0 … â_{H−1}, each `n × act`.
    a: Vec<f32>,
    /// Elite member per row and step.
    members: Vec<u8>,
    /// Goal-space input of the cost model (`n × goal`) and its gradient.
    cm_goal: Vec<f32>,
    d_cm_goal: Vec<f32>,
    /// dL/dŝ of the current and previous steps, dL/dĝ, dL/dâ, the actor's input gradient.
    ds_next: Vec<f32>,
    ds: Vec<f32>,
    dg: Vec<f32>,
    da: Vec<f32>,
    dx: Vec<f32>,
    dp: Vec<f32>,
}

impl Imagination {
    /// Buffers for rollouts of up to `h_max` steps over `n_max` rows.
    pub fn new(
        obs: usize,
        goal: usize,
        act: usize,
        phi: &[usize],
        view: ControllerView,
        h_max: usize,
        n_max: usize,
    ) -> Imagination {
        Imagination {
            obs,
            goal,
            act,
            h_max,
            n_max,
            phi: phi.to_vec(),
            view,
            s: vec![0.0; (h_max + 1) * n_max * obs],
            g: vec![0.0; (h_max + 1) * n_max * goal],
            a: vec![0.0; h_max * n_max * act],
            members: vec![0; h_max * n_max],
            cm_goal: vec![0.0; n_max * goal],
            d_cm_goal: vec![0.0; n_max * goal],
            ds_next: vec![0.0; n_max * obs],
            ds: vec![0.0; n_max * obs],
            dg: vec![0.0; n_max * goal],
            da: vec![0.0; n_max * act],
            dx: vec![0.0; n_max * (obs + goal)],
            dp: vec![0.0; n_max],
        }
    }

    /// Bytes [`Imagination::new`] allocates.
    pub fn memory_bytes(
        obs: usize,
        goal: usize,
        act: usize,
        goal_idx: usize,
        h_max: usize,
        n_max: usize,
    ) -> usize {
        let floats = (h_max + 1) * n_max * (obs + goal)
            + h_max * n_max * act
            + 2 * n_max * goal
            + 2 * n_max * obs
            + n_max * goal
            + n_max * act
            + n_max * (obs + goal)
            + n_max;
        floats * 4 + h_max * n_max + goal_idx * core::mem::size_of::<usize>()
    }

    /// Runs the rollout of `n` rows from states `s0` (`n × obs`) and subgoals `g0`
    /// (`n × goal`) for `h` steps and returns `mean S`. With `weight = Some(β)`, adds the
    /// gradient of `β·mean S` to the actor's parameter gradients (the world model and the
    /// cost model get none). `first` says whether the first actor call is made here or
    /// shared with the caller ([`FirstStep::Shared`] needs a `weight`).
    #[allow(clippy::too_many_arguments)]
    pub fn run(
        &mut self,
        actor: &mut Mlp,
        slot_base: usize,
        wm: &mut WorldModel,
        cm: &mut CostModel,
        cm_slot: usize,
        s0: &[f32],
        g0: &[f32],
        n: usize,
        h: usize,
        elite_rng: &mut Rng,
        weight: Option<f32>,
        first: FirstStep<'_>,
    ) -> f32 {
        assert!(h >= 1 && h <= self.h_max && n <= self.n_max, "imagination: H {h} or n {n} out of range");
        let (od, gd, ad) = (self.obs, self.goal, self.act);
        let shared = match first {
            FirstStep::Fresh => None,
            FirstStep::Shared { da } => {
                assert!(weight.is_some(), "imagination: a shared first step needs a gradient");
                assert_eq!(da.len(), n * ad, "imagination: the shared dL/dâ₀ has {} entries", da.len());
                Some(da)
            }
        };
        // The actor slot of step `h`.
        let slot_of = |step: usize| if step == 0 && shared.is_some() { 0 } else { slot_base + step };
        self.s[..n * od].copy_from_slice(s0);
        self.g[..n * gd].copy_from_slice(g0);
        for step in 0..h {
            // â_h = π(clean(ŝ_h), ĝ_h) (step 0 possibly the caller's).
            if step == 0 && shared.is_some() {
                self.a[..n * ad].copy_from_slice(&actor.output(0)[..n * ad]);
            } else {
                let s_h = &self.s[step * self.n_max * od..][..n * od];
                let g_h = &self.g[step * self.n_max * gd..][..n * gd];
                let x = actor.input_mut(slot_base + step, n);
                for r in 0..n {
                    let row = &mut x[r * (od + gd)..(r + 1) * (od + gd)];
                    self.view.write(&s_h[r * od..(r + 1) * od], &mut row[..od]);
                    row[od..].copy_from_slice(&g_h[r * gd..(r + 1) * gd]);
                }
                let a_h = actor.forward_staged(slot_base + step, n);
                self.a[step * self.n_max * ad..][..n * ad].copy_from_slice(a_h);
            }
            // ŝ_{h+1} = WM_e(ŝ_h, â_h), a fresh elite per row.
            let members = &mut self.members[step * self.n_max..][..n];
            wm.draw_elites(elite_rng, members);
            let (s_lo, s_hi) = self.s.split_at_mut((step + 1) * self.n_max * od);
            let s_h = &s_lo[step * self.n_max * od..][..n * od];
            let s_next = &mut s_hi[..n * od];
            wm.imagine_forward(step, s_h, &self.a[step * self.n_max * ad..][..n * ad], members, n, s_next);
            // ĝ_{h+1} = φ(ŝ_h) + ĝ_h − φ(ŝ_{h+1})
            let (g_lo, g_hi) = self.g.split_at_mut((step + 1) * self.n_max * gd);
            let g_h = &g_lo[step * self.n_max * gd..][..n * gd];
            let g_next = &mut g_hi[..n * gd];
            for r in 0..n {
                for (k, &i) in self.phi.iter().enumerate() {
                    g_next[r * gd + k] = s_h[r * od + i] + g_h[r * gd + k] - s_next[r * od + i];
                }
            }
        }
        // S = CM(φ(ŝ_H), ŝ_H)
        let s_last = &self.s[h * self.n_max * od..][..n * od];
        for r in 0..n {
            for (k, &i) in self.phi.iter().enumerate() {
                self.cm_goal[r * gd + k] = s_last[r * od + i];
            }
        }
        let p = cm.forward(cm_slot, &self.cm_goal[..n * gd], s_last, n);
        let mean = p.iter().map(|&v| v as f64).sum::<f64>() / n.max(1) as f64;
        let Some(beta) = weight else {
            return mean as f32;
        };

        // Backward: dL/dS_r = β/n.
        self.dp[..n].fill(beta / n as f32);
        cm.backward_input(cm_slot, &self.dp[..n], &mut self.d_cm_goal[..n * gd], &mut self.ds_next[..n * od]);
        for r in 0..n {
            for (k, &i) in self.phi.iter().enumerate() {
                self.ds_next[r * od + i] += self.d_cm_goal[r * gd + k];
            }
        }
        self.dg[..n * gd].fill(0.0);
        for step in (0..h).rev() {
            // Through ĝ_{h+1} = φ(ŝ_h) + ĝ_h − φ(ŝ_{h+1}): the −φ(ŝ_{h+1}) part first.
            for r in 0..n {
                for (k, &i) in self.phi.iter().enumerate() {
                    self.ds_next[r * od + i] -= self.dg[r * gd + k];
                }
            }
            // Through ŝ_{h+1} = WM(ŝ_h, â_h): ds gets the identity path plus the network's.
            self.ds[..n * od].fill(0.0);
            wm.imagine_backward(
                step,
                &self.ds_next[..n * od],
                &mut self.ds[..n * od],
                &mut self.da[..n * ad],
            );
            // The φ(ŝ_h) and ĝ_h parts of the subgoal transition.
            for r in 0..n {
                for (k, &i) in self.phi.iter().enumerate() {
                    self.ds[r * od + i] += self.dg[r * gd + k];
                }
            }
            // Through â_h = π(clean(ŝ_h), ĝ_h) into the actor's parameters (and its inputs,
            // unless this is the first step, whose inputs are data).
            if step == 0 {
                if let Some(extra) = shared {
                    for (d, &e) in self.da[..n * ad].iter_mut().zip(extra) {
                        *d += e;
                    }
                }
                actor.backward(slot_of(0), &self.da[..n * ad], None, true);
            } else {
                actor.backward(slot_of(step), &self.da[..n * ad], Some(&mut self.dx[..n * (od + gd)]), true);
                for r in 0..n {
                    let dxr = &self.dx[r * (od + gd)..(r + 1) * (od + gd)];
                    for i in 0..od {
                        if self.view.sees(i) {
                            self.ds[r * od + i] += dxr[i];
                        }
                    }
                    for k in 0..gd {
                        self.dg[r * gd + k] += dxr[od + k];
                    }
                }
            }
            core::mem::swap(&mut self.ds, &mut self.ds_next);
        }
        mean as f32
    }
}
