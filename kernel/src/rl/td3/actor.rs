//! The deterministic TD3 actor: an online and a target `scale ⊙ tanh` MLP with Adam.

use crate::math::Rng;
use crate::math::persist::{Persist, PersistError, Reader, Writer};
use crate::nn::optim::digest_continue;
use crate::nn::{AdamConfig, Mlp, MlpSizes, MlpSpec, OutAct};

/// A deterministic policy `π(x) = scale ⊙ tanh(MLP(x))` with a target copy `π'` and Adam.
///
/// The online network has `slots` activation slots of `max_batch` rows (for the training
/// batch and, in the controller, one per imagined step) plus one slot of a single row used
/// only by [`Actor::act`]; the target has one slot of `max_batch` rows. Hidden layers are
/// ReLU with PyTorch's default initialisation; the target starts as a copy of the online
/// network.
///
/// Gradients accumulate over [`Actor::backward`] calls (so several loss terms, or several
/// calls of the actor in a chain, add up) until [`Actor::step`], which takes one Adam step
/// and zeroes them. Nothing allocates after construction. Wrong lengths and out-of-range
/// slots are programming errors and panic, as in [`crate::nn`].
#[derive(Clone, Debug)]
pub struct Actor {
    online: Mlp,
    target: Mlp,
    adam: AdamConfig,
    scale: Vec<f32>,
    slots: usize,
    max_batch: usize,
    // Scratch.
    scratch: Scratch,
}

/// The actor's per-call buffer: the smoothed target actions (`max_batch × actions`).
#[derive(Clone, Debug)]
struct Scratch {
    /// `max_batch × actions`: the smoothed target actions.
    smoothed: Vec<f32>,
}

impl Actor {
    /// An actor `inputs → hidden… → scale.len()` with `slots` training slots of `max_batch`
    /// rows, optimised by Adam with `adam`, initialised from `rng` (online network only; the
    /// target is a copy).
    ///
    /// Panics if a width is zero, a scale is not finite and positive, `max_batch == 0` or
    /// `slots == 0`.
    pub fn new(
        inputs: usize,
        hidden: &[usize],
        scale: &[f32],
        adam: AdamConfig,
        max_batch: usize,
        slots: usize,
        rng: &mut Rng,
    ) -> Actor {
        assert!(max_batch > 0 && slots > 0, "Actor: max_batch and slots must be positive");
        assert!(
            scale.iter().all(|s| s.is_finite() && *s > 0.0),
            "Actor: every action scale must be finite and positive"
        );
        let spec = MlpSpec::new(inputs, hidden, scale.len()).out_act(OutAct::ScaledTanh(scale.to_vec()));
        let mut rows = vec![max_batch; slots + 1];
        rows[slots] = 1;
        let online = Mlp::with_slot_rows(&spec, &rows, rng);
        drop(rows);
        // The target's own initial draw is overwritten; a fixed private stream keeps the
        // caller's stream untouched.
        let mut target = Mlp::with_slot_rows(&spec, &[max_batch], &mut Rng::from_seed(0));
        target.copy_params_from(&online);
        Actor {
            online,
            target,
            adam,
            scale: scale.to_vec(),
            slots,
            max_batch,
            scratch: Scratch { smoothed: vec![0.0; max_batch * scale.len()] },
        }
    }

    /// Keeps an untransposed copy of the online network's weights for its input gradients
    /// ([`Mlp::with_untransposed_weights`]): for an actor back-propagated into its inputs
    /// many times per step (through an imagined rollout). Same bits either way.
    pub fn with_untransposed_weights(mut self) -> Actor {
        self.online = self.online.with_untransposed_weights();
        self
    }

    /// The sizes of the actor's networks (ReLU hidden layers, a scaled-tanh output).
    fn net_sizes(inputs: usize, hidden: &[usize], actions: usize) -> MlpSizes<'_> {
        MlpSizes { inputs, hidden, outputs: actions, hidden_aux: false, out_aux: true, scales: actions }
    }

    /// Heap bytes of [`Actor::with_untransposed_weights`].
    pub fn untransposed_weights_bytes(inputs: usize, hidden: &[usize], actions: usize) -> usize {
        Mlp::untransposed_weights_bytes_of(&Actor::net_sizes(inputs, hidden, actions))
    }

    /// Heap bytes [`Actor::new`] keeps for these arguments, computed without allocating.
    pub fn memory_bytes(
        inputs: usize,
        hidden: &[usize],
        actions: usize,
        max_batch: usize,
        slots: usize,
    ) -> usize {
        let z = Actor::net_sizes(inputs, hidden, actions);
        // The online network: `slots` training slots and the one-row acting slot; the target:
        // one slot.
        Mlp::memory_bytes_of(&z, slots + 1, max_batch, slots * max_batch + 1)
            + Mlp::memory_bytes_of(&z, 1, max_batch, max_batch)
            + actions * size_of::<f32>()
            + max_batch * actions * size_of::<f32>()
    }

    /// Input width.
    pub fn inputs(&self) -> usize {
        self.online.inputs()
    }

    /// Action width.
    pub fn actions(&self) -> usize {
        self.scale.len()
    }

    /// The per-action bound `scale` (actions lie in `[−scale, scale]`).
    pub fn scale(&self) -> &[f32] {
        &self.scale
    }

    /// Number of training slots (the `slots` of [`Actor::new`]).
    pub fn slots(&self) -> usize {
        self.slots
    }

    /// Row capacity of every training slot and of the target.
    pub fn max_batch(&self) -> usize {
        self.max_batch
    }

    /// The Adam configuration.
    pub fn adam(&self) -> &AdamConfig {
        &self.adam
    }

    /// The online network.
    pub fn online(&self) -> &Mlp {
        &self.online
    }

    /// The online network, mutable (for checkpoints and tests).
    pub fn online_mut(&mut self) -> &mut Mlp {
        &mut self.online
    }

    /// The target network.
    pub fn target(&self) -> &Mlp {
        &self.target
    }

    /// The target network, mutable (for checkpoints).
    pub fn target_mut(&mut self) -> &mut Mlp {
        &mut self.target
    }

    /// The deterministic action `π(obs)` for one observation, written to `out`
    /// (`actions` entries). Runs in the actor's own one-row slot, so it never disturbs the
    /// training slots.
    pub fn act(&mut self, obs: &[f32], out: &mut [f32]) {
        assert_eq!(out.len(), self.scale.len(), "Actor::act: out has {} entries", out.len());
        let y = self.online.forward(self.slots, obs, 1);
        out.copy_from_slice(y);
    }

    /// Forward pass of `n` rows of `x` in training slot `slot`; returns the `n × actions`
    /// actions and keeps the activations for [`Actor::backward`].
    pub fn forward(&mut self, slot: usize, x: &[f32], n: usize) -> &[f32] {
        self.check_slot(slot);
        self.online.forward(slot, x, n)
    }

    /// The input buffer of training slot `slot` for `n` rows, to be filled in place before
    /// [`Actor::forward_staged`].
    pub fn input_mut(&mut self, slot: usize, n: usize) -> &mut [f32] {
        self.check_slot(slot);
        self.online.input_mut(slot, n)
    }

    /// Forward pass of the `n` rows staged through [`Actor::input_mut`].
    pub fn forward_staged(&mut self, slot: usize, n: usize) -> &[f32] {
        self.check_slot(slot);
        self.online.forward_staged(slot, n)
    }

    /// The actions of the last forward pass in training slot `slot`.
    pub fn output(&self, slot: usize) -> &[f32] {
        self.check_slot(slot);
        self.online.output(slot)
    }

    /// Back-propagates `d_action` = dL/d(action) (`rows × actions`) through the last
    /// forward pass in `slot`, **adding** the parameter gradients, and writes dL/dx to `dx`
    /// when given.
    pub fn backward(&mut self, slot: usize, d_action: &[f32], dx: Option<&mut [f32]>) {
        self.check_slot(slot);
        self.online.backward(slot, d_action, dx, true);
    }

    /// Like [`Actor::backward`], but **adds** dL/dx to `dx` (for an input that also feeds
    /// other paths of a chain, such as an imagined state).
    pub fn backward_add(&mut self, slot: usize, d_action: &[f32], dx: &mut [f32]) {
        self.check_slot(slot);
        self.online.backward_add(slot, d_action, dx, true);
    }

    /// Sets the accumulated gradients to zero.
    pub fn zero_grad(&mut self) {
        self.online.zero_grad();
    }

    /// One Adam step from the accumulated gradients, then zeroes them.
    pub fn step(&mut self) {
        self.online.adam_step(&self.adam);
        self.online.zero_grad();
    }

    /// Polyak update of the target, `θ' ← τ·θ + (1 − τ)·θ'`.
    pub fn soft_update(&mut self, tau: f64) {
        self.target.polyak_from(&self.online, tau);
    }

    /// Target forward pass `π'(x)` of `n` rows; returns the `n × actions` actions.
    pub fn target_forward(&mut self, x: &[f32], n: usize) -> &[f32] {
        self.target.forward(0, x, n)
    }

    /// The target's input buffer for `n` rows, to be filled before
    /// [`Actor::target_forward_staged`].
    pub fn target_input_mut(&mut self, n: usize) -> &mut [f32] {
        self.target.input_mut(0, n)
    }

    /// Target forward pass of the `n` rows staged through [`Actor::target_input_mut`].
    pub fn target_forward_staged(&mut self, n: usize) -> &[f32] {
        self.target.forward_staged(0, n)
    }

    /// TD3's target policy smoothing on the last target forward pass:
    /// `clip(π'(x) + clip(σ·ε, −c, c), −scale, scale)` with `ε ~ N(0, 1)` drawn from `rng`
    /// row by row (`sigma` and `clip` are fractions of each dimension's half-range). Returns the
    /// `rows × actions` smoothed actions (kept in the actor until the next call).
    pub fn smoothed_target_action(&mut self, sigma: f64, clip: f64, rng: &mut Rng) -> &[f32] {
        let y = self.target.output(0);
        let out = &mut self.scratch.smoothed[..y.len()];
        out.copy_from_slice(y);
        add_clipped_noise(out, &self.scale, sigma, clip, rng);
        out
    }

    /// FNV-1a digest of the online parameters and Adam moments, the target parameters and
    /// the Adam step count.
    pub fn digest(&self) -> u64 {
        self.digest_continue(0xCBF2_9CE4_8422_2325)
    }

    /// Continues a digest (see [`Actor::digest`]).
    pub fn digest_continue(&self, h: u64) -> u64 {
        let h = digest_continue(h, self.online.state());
        let h = digest_continue(h, self.target.params());
        digest_steps(h, self.online.adam_steps())
    }

    #[track_caller]
    fn check_slot(&self, slot: usize) {
        assert!(slot < self.slots, "Actor: slot {slot} out of range ({} training slots)", self.slots);
    }
}

/// Hashes a step counter into an FNV-1a digest.
pub(crate) fn digest_steps(mut h: u64, steps: u64) -> u64 {
    for b in steps.to_le_bytes() {
        h ^= b as u64;
        h = h.wrapping_mul(0x0000_0100_0000_01B3);
    }
    h
}

/// `fraction · half_range` rounded once to single precision: a noise setting in the units of
/// one action dimension (the presets' fractions such as 1/30 of ±30 give the reference's
/// absolute numbers bit for bit).
pub fn of_range(fraction: f64, half_range: f32) -> f32 {
    (fraction * half_range as f64) as f32
}

/// `a_i ← clip(a_i + clip(σ_i·ε, −c_i, c_i), −scale_i, scale_i)` over `rows × scale.len()`
/// actions (row-major), with `σ_i = sigma · scale_i` and `c_i = clip · scale_i`, `ε ~ N(0, 1)`
/// drawn in element order: TD3's target policy smoothing.
pub fn add_clipped_noise(actions: &mut [f32], scale: &[f32], sigma: f64, clip: f64, rng: &mut Rng) {
    let w = scale.len();
    assert!(
        w > 0 && actions.len().is_multiple_of(w),
        "add_clipped_noise: {} actions for width {w}",
        actions.len()
    );
    for row in actions.chunks_exact_mut(w) {
        for (a, &s) in row.iter_mut().zip(scale) {
            let (sigma, clip) = (of_range(sigma, s), of_range(clip, s));
            let e = (sigma * rng.normal_f32()).clamp(-clip, clip);
            *a = (*a + e).clamp(-s, s);
        }
    }
}

/// `a_i ← clip(a_i + σ_i·ε, −scale_i, scale_i)` over `rows × scale.len()` actions, with
/// `σ_i = sigma · scale_i` and `ε ~ N(0, 1)` drawn in element order: Gaussian exploration noise.
pub fn add_exploration_noise(actions: &mut [f32], scale: &[f32], sigma: f64, rng: &mut Rng) {
    let w = scale.len();
    assert!(
        w > 0 && actions.len().is_multiple_of(w),
        "add_exploration_noise: {} actions for width {w}",
        actions.len()
    );
    for row in actions.chunks_exact_mut(w) {
        for (a, &s) in row.iter_mut().zip(scale) {
            *a = (*a + of_range(sigma, s) * rng.normal_f32()).clamp(-s, s);
        }
    }
}

/// The online network's state and the target's parameters.
impl Persist for Actor {
    fn save(&self, w: &mut Writer<'_>) {
        self.online.save(w);
        self.target.save_params(w);
    }
    fn load(&mut self, r: &mut Reader<'_>) -> Result<(), PersistError> {
        self.online.load(r)?;
        self.target.load_params(r)
    }
}

impl Actor {
    /// Bytes of the [`Persist`] form of an actor of `n_params` parameters.
    pub const fn persist_bytes(n_params: usize) -> usize {
        Mlp::persist_bytes(n_params) + Mlp::params_persist_bytes(n_params)
    }

    /// The online network alone (what acting needs; a policy for deployment).
    pub fn policy(&self) -> &Mlp {
        &self.online
    }

    /// Writes the online parameters (a policy for deployment).
    pub fn save_policy(&self, w: &mut Writer<'_>) {
        self.online.save_params(w);
    }

    /// Reads what [`Actor::save_policy`] wrote (the target gets the same parameters).
    pub fn load_policy(&mut self, r: &mut Reader<'_>) -> Result<(), PersistError> {
        self.online.load_params(r)?;
        if r.applying() {
            self.target.copy_params_from(&self.online);
        }
        Ok(())
    }
}
