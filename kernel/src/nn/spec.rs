//! Network specifications, parameter layout and initialisation.

use core::fmt;

use super::activation::{Activation, OutAct};
use crate::math::Rng;

/// Parameter initialisation.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash)]
pub enum Init {
    /// PyTorch's `nn.Linear` default: Kaiming-uniform with `a = √5`, i.e. weights
    /// `U(−1/√in, 1/√in)`, and biases `U(−1/√in, 1/√in)`. Weights are drawn in PyTorch's
    /// order (`W[o][k]`, `o` outer), then the biases, layer by layer.
    TorchDefault,
    /// MBPO's world-model init: weights from a normal with `σ = 1/(2√in)` truncated at `±2σ`
    /// (redrawn until inside), biases 0. Drawn in the stored `wt[k][o]` order (MBPO's
    /// ensemble weights are `E × in × out`). The vendored code keeps the first of four draws
    /// that falls inside and, in the (p ≈ 4·10⁻⁶) case that none does, the first draw; this
    /// port simply redraws.
    TruncatedNormal,
}

/// The shape of a multi-layer perceptron: `inputs → hidden[0] → … → outputs`.
///
/// Every hidden layer is `hidden_act(W·x + b)`; the output layer is `out_act(W·x + b)`.
#[derive(Clone, Debug, PartialEq)]
pub struct MlpSpec {
    /// Input width.
    pub inputs: usize,
    /// Hidden widths (may be empty: one linear layer).
    pub hidden: Vec<usize>,
    /// Output width.
    pub outputs: usize,
    /// Activation of every hidden layer.
    pub hidden_act: Activation,
    /// Activation of the output layer.
    pub out_act: OutAct,
    /// Parameter initialisation.
    pub init: Init,
}

impl MlpSpec {
    /// A spec with ReLU hidden layers, a linear output and PyTorch's default init.
    pub fn new(inputs: usize, hidden: &[usize], outputs: usize) -> MlpSpec {
        MlpSpec {
            inputs,
            hidden: hidden.to_vec(),
            outputs,
            hidden_act: Activation::Relu,
            out_act: OutAct::Identity,
            init: Init::TorchDefault,
        }
    }

    /// The same spec with another hidden activation.
    pub fn hidden_act(mut self, act: Activation) -> MlpSpec {
        self.hidden_act = act;
        self
    }

    /// The same spec with another output activation.
    pub fn out_act(mut self, act: OutAct) -> MlpSpec {
        self.out_act = act;
        self
    }

    /// The same spec with another initialisation.
    pub fn init(mut self, init: Init) -> MlpSpec {
        self.init = init;
        self
    }

    /// Number of linear layers (`hidden.len() + 1`).
    pub fn layers(&self) -> usize {
        self.hidden.len() + 1
    }

    /// `(inputs, outputs)` of linear layer `l`.
    pub fn layer_dims(&self, l: usize) -> (usize, usize) {
        let n = self.hidden.len();
        assert!(l <= n, "layer {l} out of range ({} layers)", n + 1);
        let i = if l == 0 { self.inputs } else { self.hidden[l - 1] };
        let o = if l == n { self.outputs } else { self.hidden[l] };
        (i, o)
    }

    /// Number of parameters (weights and biases of every layer).
    pub fn param_count(&self) -> usize {
        (0..self.layers())
            .map(|l| {
                let (i, o) = self.layer_dims(l);
                i * o + o
            })
            .sum()
    }

    /// Checks that every width is positive and that the output scales (if any) are finite
    /// and one per output.
    pub fn validate(&self) -> Result<(), SpecError> {
        if self.inputs == 0 {
            return Err(SpecError::ZeroInputs);
        }
        if self.outputs == 0 {
            return Err(SpecError::ZeroOutputs);
        }
        if let Some(layer) = self.hidden.iter().position(|&w| w == 0) {
            return Err(SpecError::ZeroWidth { layer });
        }
        if let OutAct::ScaledTanh(s) = &self.out_act {
            if s.len() != self.outputs {
                return Err(SpecError::ScaleLen { got: s.len(), want: self.outputs });
            }
            if s.iter().any(|v| !v.is_finite()) {
                return Err(SpecError::NonFiniteScale);
            }
        }
        Ok(())
    }

    /// The sizes its memory depends on.
    pub fn sizes(&self) -> MlpSizes<'_> {
        MlpSizes {
            inputs: self.inputs,
            hidden: &self.hidden,
            outputs: self.outputs,
            hidden_aux: self.hidden_act.needs_aux(),
            out_aux: self.out_act.needs_aux(),
            scales: match &self.out_act {
                OutAct::ScaledTanh(s) => s.len(),
                _ => 0,
            },
        }
    }
}

/// What an [`MlpSpec`]'s memory depends on, borrowed: a network's bytes can be counted from
/// widths alone, without forming (and allocating) a spec.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct MlpSizes<'a> {
    pub inputs: usize,
    pub hidden: &'a [usize],
    pub outputs: usize,
    /// The hidden activation keeps an auxiliary buffer (Swish's σ).
    pub hidden_aux: bool,
    /// The output activation keeps an auxiliary buffer (the scaled tanh's tanh).
    pub out_aux: bool,
    /// Output scales the spec owns (a scaled tanh's; 0 otherwise).
    pub scales: usize,
}

impl MlpSizes<'_> {
    /// Number of linear layers.
    pub fn layers(&self) -> usize {
        self.hidden.len() + 1
    }

    /// Number of parameters.
    pub fn param_count(&self) -> usize {
        dense_param_count(self.inputs, self.hidden, self.outputs)
    }

    /// The widest of inputs, hidden widths and outputs.
    pub fn max_width(&self) -> usize {
        self.hidden.iter().copied().fold(self.inputs.max(self.outputs), usize::max)
    }

    /// Columns of one activation-slot row (inputs, every layer's output and auxiliary buffer).
    pub fn slot_cols(&self) -> usize {
        let hidden: usize = self.hidden.iter().map(|&h| h * (1 + self.hidden_aux as usize)).sum();
        self.inputs + hidden + self.outputs * (1 + self.out_aux as usize)
    }

    /// Heap bytes a spec of these sizes owns (its hidden widths and output scales).
    pub fn spec_heap_bytes(&self) -> usize {
        size_of_val(self.hidden) + self.scales * size_of::<f32>()
    }
}

/// An invalid [`MlpSpec`].
#[derive(Clone, Debug, PartialEq, Eq)]
pub enum SpecError {
    /// `inputs` is 0.
    ZeroInputs,
    /// `outputs` is 0.
    ZeroOutputs,
    /// Hidden layer `layer` has width 0.
    ZeroWidth {
        /// Index into `hidden`.
        layer: usize,
    },
    /// `ScaledTanh` has `got` scales for `want` outputs.
    ScaleLen {
        /// Number of scales given.
        got: usize,
        /// Number of outputs.
        want: usize,
    },
    /// A `ScaledTanh` scale is NaN or infinite.
    NonFiniteScale,
}

impl fmt::Display for SpecError {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match self {
            SpecError::ZeroInputs => write!(f, "network has 0 inputs"),
            SpecError::ZeroOutputs => write!(f, "network has 0 outputs"),
            SpecError::ZeroWidth { layer } => write!(f, "hidden layer {layer} has width 0"),
            SpecError::ScaleLen { got, want } => {
                write!(f, "scaled tanh has {got} scales for {want} outputs")
            }
            SpecError::NonFiniteScale => write!(f, "scaled tanh has a non-finite scale"),
        }
    }
}

impl std::error::Error for SpecError {}

/// Where one linear layer lives in a parameter block and in a slot.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub(crate) struct LayerShape {
    pub inp: usize,
    pub out: usize,
    /// Offset of `wt` (`inp × out`) in a member's parameter block; `b` follows at `b_off`.
    pub w_off: usize,
    pub b_off: usize,
    /// Column offset (see [`Shape`]) of this layer's input, output and auxiliary buffers.
    pub col_in: usize,
    pub col_post: usize,
    /// Whether an auxiliary buffer (same width as the output) follows the output buffer.
    pub aux: bool,
}

/// The parameter and activation layout derived from a spec.
///
/// A member's parameter block is `[wt_0 | b_0 | wt_1 | b_1 | …]`. A slot of capacity `cap`
/// rows is `[x | post_0 | aux_0? | post_1 | aux_1? | …]`, each buffer `cap × width`, so a
/// buffer starting at column `c` starts at `cap · c` in the slot.
#[derive(Clone, Debug, PartialEq)]
pub(crate) struct Shape {
    pub layers: Vec<LayerShape>,
    pub n_params: usize,
    /// Columns per slot row (the sum of all buffer widths).
    pub slot_cols: usize,
    /// The widest of inputs, hidden widths and outputs.
    pub max_width: usize,
}

impl Shape {
    pub fn new(spec: &MlpSpec) -> Shape {
        let n = spec.layers();
        let mut layers = Vec::with_capacity(n);
        let mut p = 0;
        let mut col = spec.inputs;
        let mut col_in = 0;
        let mut max_width = spec.inputs;
        for l in 0..n {
            let (inp, out) = spec.layer_dims(l);
            let aux = if l + 1 == n { spec.out_act.needs_aux() } else { spec.hidden_act.needs_aux() };
            layers.push(LayerShape { inp, out, w_off: p, b_off: p + inp * out, col_in, col_post: col, aux });
            p += inp * out + out;
            col_in = col;
            col += out * (1 + aux as usize);
            max_width = max_width.max(out);
        }
        Shape { layers, n_params: p, slot_cols: col, max_width }
    }

    /// Heap bytes owned by a `Shape` of `z`, without building it.
    pub fn heap_bytes(z: &MlpSizes<'_>) -> usize {
        z.layers() * size_of::<LayerShape>()
    }
}

/// Initialises one member's parameter block (`params.len() == shape.n_params`).
pub(crate) fn init_params(spec: &MlpSpec, shape: &Shape, params: &mut [f32], rng: &mut Rng) {
    debug_assert_eq!(params.len(), shape.n_params);
    for ly in &shape.layers {
        let (wt, rest) = params[ly.w_off..].split_at_mut(ly.inp * ly.out);
        let b = &mut rest[..ly.out];
        match spec.init {
            Init::TorchDefault => {
                let bound = (1.0 / libm::sqrt(ly.inp as f64)) as f32;
                for o in 0..ly.out {
                    for k in 0..ly.inp {
                        wt[k * ly.out + o] = rng.range_f32(-bound, bound);
                    }
                }
                for v in b.iter_mut() {
                    *v = rng.range_f32(-bound, bound);
                }
            }
            Init::TruncatedNormal => {
                let std = 1.0 / (2.0 * libm::sqrt(ly.inp as f64));
                for w in wt.iter_mut() {
                    let z = loop {
                        let z = rng.normal_f64();
                        if z > -2.0 && z < 2.0 {
                            break z;
                        }
                    };
                    *w = (z * std) as f32;
                }
                b.fill(0.0);
            }
        }
    }
}

/// Parameters of a dense network `inputs → hidden… → outputs` (weights and biases).
pub const fn dense_param_count(inputs: usize, hidden: &[usize], outputs: usize) -> usize {
    let mut prev = inputs;
    let mut n = 0;
    let mut i = 0;
    while i < hidden.len() {
        n += prev * hidden[i] + hidden[i];
        prev = hidden[i];
        i += 1;
    }
    n + prev * outputs + outputs
}
