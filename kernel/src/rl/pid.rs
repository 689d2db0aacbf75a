//! The PID Lagrangian of the reference (docs/reference-notes.md#pid-lagrangian).
//!
//! The multiplier is not learned by gradient ascent: a PID controller on the mean episode
//! cost `J_c` of the last few episodes sets it. With `δ = J_c − d`:
//!
//! ```text
//! I      ← max(0, I + ki·δ)
//! P      ← α_p·P + (1 − α_p)·δ
//! D_ema  ← α_d·D_ema + (1 − α_d)·J_c
//! D      = max(0, D_ema − hist[oldest])
//! λ      = max(0, kp·P + I + kd·D)
//! hist.push(D_ema)            (a ring of d_delay values, initialised to [0])
//! ```

/// Gains and constants of the PID Lagrangian.
use crate::math::persist::{Persist, PersistError, Reader, Writer};

#[derive(Clone, Copy, Debug, PartialEq)]
pub struct PidConfig {
    pub kp: f64,
    pub ki: f64,
    pub kd: f64,
    /// Length of the D-term history (`d_delay`).
    pub d_delay: usize,
    pub alpha_p: f64,
    pub alpha_d: f64,
    /// Initial integral term (= initial λ).
    pub init: f64,
    /// The cost limit d.
    pub cost_limit: f64,
}

impl Default for PidConfig {
    /// The reference constants (`main.py`): kp 1e-6, ki 1e-7, kd 1e-7, delay 10,
    /// α_p = α_d = 0.95, I₀ = 0, d = 25.
    fn default() -> Self {
        PidConfig {
            kp: 1e-6,
            ki: 1e-7,
            kd: 1e-7,
            d_delay: 10,
            alpha_p: 0.95,
            alpha_d: 0.95,
            init: 0.0,
            cost_limit: 25.0,
        }
    }
}

/// Maximum supported `d_delay` (the history lives inline, so nothing allocates).
pub const MAX_D_DELAY: usize = 64;

/// The PID Lagrangian's state.
#[derive(Clone, Debug, PartialEq)]
pub struct PidLagrangian {
    cfg: PidConfig,
    integral: f64,
    p_ema: f64,
    d_ema: f64,
    hist: [f64; MAX_D_DELAY],
    hist_len: usize,
    hist_start: usize,
    lambda: f64,
}

impl PidLagrangian {
    /// A controller with λ = `cfg.init`. `cfg.d_delay` must be in 1..=MAX_D_DELAY.
    pub fn new(cfg: PidConfig) -> PidLagrangian {
        assert!((1..=MAX_D_DELAY).contains(&cfg.d_delay), "d_delay out of range");
        let mut hist = [0.0; MAX_D_DELAY];
        hist[0] = 0.0;
        PidLagrangian {
            cfg,
            integral: cfg.init,
            p_ema: 0.0,
            d_ema: 0.0,
            hist,
            hist_len: 1,
            hist_start: 0,
            lambda: cfg.init.max(0.0),
        }
    }

    pub fn config(&self) -> &PidConfig {
        &self.cfg
    }

    /// The current multiplier λ ≥ 0.
    pub fn lambda(&self) -> f64 {
        self.lambda
    }

    /// One PID update with the measured cost `j_c`; returns the new λ.
    pub fn update(&mut self, j_c: f64) -> f64 {
        let c = &self.cfg;
        let delta = j_c - c.cost_limit;
        self.integral = (self.integral + c.ki * delta).max(0.0);
        self.p_ema = c.alpha_p * self.p_ema + (1.0 - c.alpha_p) * delta;
        self.d_ema = c.alpha_d * self.d_ema + (1.0 - c.alpha_d) * j_c;
        let oldest = self.hist[self.hist_start];
        let d = (self.d_ema - oldest).max(0.0);
        self.lambda = (c.kp * self.p_ema + self.integral + c.kd * d).max(0.0);
        // deque(maxlen = d_delay).append(D_ema)
        if self.hist_len < c.d_delay {
            let at = (self.hist_start + self.hist_len) % c.d_delay;
            self.hist[at] = self.d_ema;
            self.hist_len += 1;
        } else {
            self.hist[self.hist_start] = self.d_ema;
            self.hist_start = (self.hist_start + 1) % c.d_delay;
        }
        self.lambda
    }
}

/// A window of the last `N ≤ 64` episode costs (the reference's `deque(maxlen=10)`), whose
/// mean is `J_c`.
#[derive(Clone, Debug, PartialEq)]
pub struct CostWindow {
    vals: [f64; MAX_D_DELAY],
    cap: usize,
    len: usize,
    next: usize,
}

impl CostWindow {
    pub fn new(cap: usize) -> CostWindow {
        assert!((1..=MAX_D_DELAY).contains(&cap), "cost window size out of range");
        CostWindow { vals: [0.0; MAX_D_DELAY], cap, len: 0, next: 0 }
    }
    pub fn push(&mut self, cost: f64) {
        self.vals[self.next] = cost;
        self.next = (self.next + 1) % self.cap;
        self.len = (self.len + 1).min(self.cap);
    }
    pub fn len(&self) -> usize {
        self.len
    }
    pub fn is_empty(&self) -> bool {
        self.len == 0
    }
    /// Mean of the held values in insertion order (0 when empty).
    pub fn mean(&self) -> f64 {
        if self.len == 0 {
            return 0.0;
        }
        let start = if self.len < self.cap { 0 } else { self.next };
        let mut s = 0.0;
        for i in 0..self.len {
            s += self.vals[(start + i) % self.cap];
        }
        s / self.len as f64
    }
}

impl PidLagrangian {
    /// Bytes of the [`Persist`] form.
    pub const PERSIST_BYTES: usize = 4 * 8 + MAX_D_DELAY * 8 + 2 * 8;
}

/// The controller's terms and its D-term history.
impl Persist for PidLagrangian {
    fn save(&self, w: &mut Writer<'_>) {
        for v in [self.integral, self.p_ema, self.d_ema, self.lambda] {
            w.u64(v.to_bits());
        }
        self.hist.save(w);
        w.u64(self.hist_len as u64);
        w.u64(self.hist_start as u64);
    }
    fn load(&mut self, r: &mut Reader<'_>) -> Result<(), PersistError> {
        let mut terms = [0.0f64; 4];
        for t in &mut terms {
            *t = f64::from_bits(r.u64()?);
        }
        let mut hist = [0.0; MAX_D_DELAY];
        r.local(&mut hist)?;
        let delay = self.cfg.d_delay;
        let len = r.usize_at_most(delay)?;
        let start = r.usize_at_most(delay - 1)?;
        if len == 0 || (len < delay && start != 0) {
            return Err(r.error("the PID history's cursor does not match its length"));
        }
        if r.applying() {
            [self.integral, self.p_ema, self.d_ema, self.lambda] = terms;
            (self.hist, self.hist_len, self.hist_start) = (hist, len, start);
        }
        Ok(())
    }
}

impl CostWindow {
    /// Bytes of the [`Persist`] form.
    pub const PERSIST_BYTES: usize = MAX_D_DELAY * 8 + 2 * 8;
}

/// The episode costs held and the cursor.
impl Persist for CostWindow {
    fn save(&self, w: &mut Writer<'_>) {
        self.vals.save(w);
        w.u64(self.len as u64);
        w.u64(self.next as u64);
    }
    fn load(&mut self, r: &mut Reader<'_>) -> Result<(), PersistError> {
        let mut vals = [0.0; MAX_D_DELAY];
        r.local(&mut vals)?;
        let len = r.usize_at_most(self.cap)?;
        let next = r.usize_at_most(self.cap - 1)?;
        if len < self.cap && next != len {
            return Err(r.error("the cost window's cursor does not match its length"));
        }
        if r.applying() {
            (self.vals, self.len, self.next) = (vals, len, next);
        }
        Ok(())
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// A straightforward transcription of the reference's Python, with a growable deque.
    fn reference(costs: &[f64], cfg: PidConfig) -> Vec<f64> {
        let (mut i, mut p, mut d_ema) = (cfg.init, 0.0f64, 0.0f64);
        let mut hist = std::collections::VecDeque::from(vec![0.0f64]);
        let mut out = vec![];
        for &j in costs {
            let delta = j - cfg.cost_limit;
            i = (i + cfg.ki * delta).max(0.0);
            p = cfg.alpha_p * p + (1.0 - cfg.alpha_p) * delta;
            d_ema = cfg.alpha_d * d_ema + (1.0 - cfg.alpha_d) * j;
            let d = (d_ema - hist[0]).max(0.0);
            out.push((cfg.kp * p + i + cfg.kd * d).max(0.0));
            hist.push_back(d_ema);
            if hist.len() > cfg.d_delay {
                hist.pop_front();
            }
        }
        out
    }

    #[test]
    fn matches_reference_transcription() {
        let cfg = PidConfig { kp: 0.05, ki: 0.01, kd: 0.02, d_delay: 3, ..PidConfig::default() };
        let costs: Vec<f64> = (0..40).map(|k| 25.0 + 30.0 * ((k as f64) * 0.7).sin()).collect();
        let want = reference(&costs, cfg);
        let mut pid = PidLagrangian::new(cfg);
        for (k, &c) in costs.iter().enumerate() {
            assert_eq!(pid.update(c).to_bits(), want[k].to_bits(), "step {k}");
        }
    }

    #[test]
    fn lambda_rises_above_limit_and_stays_zero_below() {
        let mut pid = PidLagrangian::new(PidConfig { ki: 1e-3, ..PidConfig::default() });
        for _ in 0..100 {
            pid.update(0.0);
        }
        assert_eq!(pid.lambda(), 0.0);
        let mut last = 0.0;
        for _ in 0..100 {
            let l = pid.update(100.0);
            assert!(l >= last);
            last = l;
        }
        assert!(last > 0.05, "λ should have grown, got {last}");
    }

    #[test]
    fn cost_window_mean_of_last_values() {
        let mut w = CostWindow::new(3);
        assert_eq!(w.mean(), 0.0);
        w.push(1.0);
        w.push(2.0);
        assert_eq!(w.mean(), 1.5);
        w.push(3.0);
        w.push(10.0);
        assert_eq!(w.mean(), 5.0);
    }
}
