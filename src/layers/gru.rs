//! The convolutional GRU cell of the update operator (IGEV `ConvGRU`, spec §12.4) and its DMIO
//! time-conditioned form, the T-GRU (spec §12.6, paper Eq. (16)).
//!
//! One module serves both: a T-GRU is a [`ConvGru`] whose forward is given a time embedding
//! `t_e`. It adds no parameters, so its names stay `convz`, `convr`, `convq` and IGEV weights
//! load into it unchanged.

use super::conv::{Conv2d, ConvSpec};
use super::module::{Entry, Init, Module};
use crate::autograd::{Tape, Var};
use crate::tensor::Float;

/// IGEV's `ConvGRU(hidden_dim, input_dim)`: three 3×3 convolutions (pad 1, with bias) from
/// `hidden + input` channels to `hidden` channels, `convz`, `convr` and `convq`, each with
/// weight `[hidden, hidden + input, 3, 3]`.
pub struct ConvGru<T: Float> {
    /// The update-gate conv `Conv_z` (state_dict prefix `convz`).
    pub convz: Conv2d<T>,
    /// The reset-gate conv `Conv_r` (state_dict prefix `convr`).
    pub convr: Conv2d<T>,
    /// The candidate-state conv `Conv_q` over `cat[r ⊙ h, x]` (state_dict prefix `convq`).
    pub convq: Conv2d<T>,
    hidden: usize,
    input: usize,
}

/// The precomputed context biases `(c_z, c_r, c_q)` of one GRU level, each `[B, hidden, H, W]`
/// (from the context network's gate-bias convs, spec §10).
#[derive(Clone, Copy)]
pub struct GateBiases<'a, T: Float> {
    /// The bias `c_z` added to the update gate's pre-activation.
    pub cz: &'a Var<T>,
    /// The bias `c_r` added to the reset gate's pre-activation.
    pub cr: &'a Var<T>,
    /// The bias `c_q` added to the candidate state's pre-activation.
    pub cq: &'a Var<T>,
}

impl<T: Float> ConvGru<T> {
    /// A cell with `hidden` state channels reading `input` channels (the total over all the
    /// inputs it is given), PyTorch's default initialisation, in `init`'s scope.
    pub fn new(init: &Init, hidden: usize, input: usize) -> Self {
        let conv = |name: &str| {
            ConvSpec::new(hidden + input, hidden, 3)
                .padding(1)
                .build(&init.sub(name))
        };
        Self {
            convz: conv("convz"),
            convr: conv("convr"),
            convq: conv("convq"),
            hidden,
            input,
        }
    }

    /// Number of hidden-state channels.
    pub fn hidden_dim(&self) -> usize {
        self.hidden
    }

    /// Number of input channels (all inputs together).
    pub fn input_dim(&self) -> usize {
        self.input
    }

    /// One step from `h [B, hidden, H, W]`, with `x = cat[inputs…]` along channels (in the given
    /// order) and the gate biases `c` (spec §12.4):
    ///
    /// * `z = σ(Conv_z(cat[h, x]) + c_z)`
    /// * `r = σ(Conv_r(cat[h, x]) + c_r)`
    /// * `q = tanh(Conv_q(cat[r ⊙ h, x]) + c_q)`
    /// * `h' = (1 − z) ⊙ h + z ⊙ q`
    ///
    /// With a time embedding `t_e [B, hidden]` this is the T-GRU of Eq. (16) (spec §12.6): the
    /// same `t_e`, broadcast over pixels, is added to all three pre-activations after the
    /// context bias, e.g. `z = σ(Conv_z(cat[h, x]) + c_z + t_e)`.
    pub fn forward(
        &self,
        tape: &Tape<T>,
        h: &Var<T>,
        inputs: &[&Var<T>],
        c: GateBiases<'_, T>,
        t_e: Option<&Var<T>>,
    ) -> Var<T> {
        let hs = h.shape();
        let widths: Vec<usize> = inputs.iter().map(|x| x.shape()[1]).collect();
        assert!(
            hs.len() == 4 && hs[1] == self.hidden,
            "ConvGru: hidden state {hs:?} is not [B, {}, H, W]",
            self.hidden
        );
        assert!(
            !inputs.is_empty() && widths.iter().sum::<usize>() == self.input,
            "ConvGru: input channels {widths:?} do not add up to {}",
            self.input
        );
        let t_e = t_e.map(|t| {
            assert!(
                t.shape() == [hs[0], self.hidden],
                "ConvGru: time embedding {:?} is not [{}, {}]",
                t.shape(),
                hs[0],
                self.hidden
            );
            t.reshape(&[hs[0], self.hidden, 1, 1])
        });
        // A pre-activation: conv output + context bias (+ time embedding).
        let pre = |conv: &Conv2d<T>, x: &Var<T>, bias: &Var<T>| {
            let a = conv.forward(tape, x).add(bias);
            match &t_e {
                Some(t) => a.add(t),
                None => a,
            }
        };
        let x = match inputs {
            [one] => (*one).clone(),
            _ => Var::concat(inputs, 1),
        };
        let hx = Var::concat(&[h, &x], 1);
        let z = pre(&self.convz, &hx, c.cz).sigmoid();
        let r = pre(&self.convr, &hx, c.cr).sigmoid();
        let rhx = Var::concat(&[&r.mul(h), &x], 1);
        let q = pre(&self.convq, &rhx, c.cq).tanh();
        // (1 − z) ⊙ h + z ⊙ q, with 1 − z as −z + 1.
        z.neg().add_scalar(T::one()).mul(h).add(&z.mul(&q))
    }
}

impl<T: Float> Module<T> for ConvGru<T> {
    fn visit<'a>(&'a self, f: &mut dyn FnMut(Entry<'a, T>)) {
        self.convz.visit(f);
        self.convr.visit(f);
        self.convq.visit(f);
    }
}
