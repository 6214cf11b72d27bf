//! Layer cases: the recurrent modules of the update operator — the ConvGRU (spec §12.4), the
//! T-GRU (§12.6, Eq. (16)) and the time encoder (§13), alone and chained.
//!
//! GRU inputs are listed in IGEV's argument order: `h, cz, cr, cq, x…` (then `t_e`). The time
//! encoder's `t` is data, not a case input (every input is differentiated and finite-differenced):
//! it is fixed to [`TIMES`] inside the cases, as in the torch mirror.

use super::{built, layer_case, LayerCase};
use crate::autograd::{Tape, Var};
use crate::check::cases::{input, Domain, Input};
use crate::layers::gru::{ConvGru, GateBiases};
use crate::layers::module::{Entry, Init, Module};
use crate::layers::time_encoder::TimeEncoder;
use crate::tensor::Float;

/// The diffusion times of the two samples in the time-encoder cases.
pub const TIMES: [f64; 2] = [0.3, 0.85];

const B: usize = 2;
const H: usize = 3;
const W: usize = 4;

/// A time encoder feeding a T-GRU, as `update_block` chains `time_encoder` and `gru04`.
pub struct TimeConditionedGru<T: Float> {
    /// The time encoder whose embedding `t_e` conditions the GRU (state_dict prefix
    /// `time_encoder`).
    pub time_encoder: TimeEncoder<T>,
    /// The T-GRU (state_dict prefix `gru04`).
    pub gru04: ConvGru<T>,
}

impl<T: Float> Module<T> for TimeConditionedGru<T> {
    fn visit<'a>(&'a self, f: &mut dyn FnMut(Entry<'a, T>)) {
        self.time_encoder.visit(f);
        self.gru04.visit(f);
    }
}

/// The inputs `h, cz, cr, cq` of a cell with `hidden` channels, then one input per entry of
/// `widths`.
fn gru_inputs(hidden: usize, widths: &[usize]) -> Vec<Input> {
    let map = |c: usize| input(Domain::Any, &[B, c, H, W]);
    let mut v: Vec<Input> = (0..4).map(|_| map(hidden)).collect();
    v.extend(widths.iter().map(|&c| map(c)));
    v
}

/// `gru.forward` on the case inputs `[h, cz, cr, cq, x_0 … x_{n−1}]` and an optional `t_e`.
fn step<T: Float>(
    gru: &ConvGru<T>,
    tape: &Tape<T>,
    xs: &[Var<T>],
    n: usize,
    t_e: Option<&Var<T>>,
) -> Var<T> {
    let c = GateBiases {
        cz: &xs[1],
        cr: &xs[2],
        cq: &xs[3],
    };
    let inputs: Vec<&Var<T>> = xs[4..4 + n].iter().collect();
    gru.forward(tape, &xs[0], &inputs, c, t_e)
}

/// The cases of this family, in a fixed order.
pub fn cases<T: Float>() -> Vec<LayerCase<T>> {
    vec![
        layer_case("conv_gru_one_input", gru_inputs(5, &[3]), |init| {
            built(ConvGru::<T>::new(init, 5, 3), |m, tape, xs| {
                step(m, tape, xs, 1, None)
            })
        }),
        // Two inputs of different widths: swapping them keeps the shapes but not the result.
        layer_case("conv_gru_two_inputs", gru_inputs(4, &[3, 2]), |init| {
            built(ConvGru::<T>::new(init, 4, 5), |m, tape, xs| {
                step(m, tape, xs, 2, None)
            })
        }),
        layer_case(
            "t_gru",
            {
                let mut v = gru_inputs(5, &[4]);
                v.push(input(Domain::Any, &[B, 5]));
                v
            },
            |init| {
                built(ConvGru::<T>::new(init, 5, 4), |m, tape, xs| {
                    step(m, tape, xs, 1, Some(&xs[5]))
                })
            },
        ),
        // No inputs: t is data; the parameters are what is checked.
        layer_case("time_encoder", Vec::new(), |init| {
            built(TimeEncoder::<T>::new(init, 8, 16, true), |m, tape, _| {
                m.forward(tape, &TIMES)
            })
        }),
        layer_case("time_encoder_t_gru", gru_inputs(6, &[4]), |init: &Init| {
            let module = TimeConditionedGru {
                time_encoder: TimeEncoder::<T>::new(&init.sub("time_encoder"), 6, 16, true),
                gru04: ConvGru::new(&init.sub("gru04"), 6, 4),
            };
            built(module, |m, tape, xs| {
                let t_e = m.time_encoder.forward(tape, &TIMES);
                step(&m.gru04, tape, xs, 1, Some(&t_e))
            })
        }),
    ]
}
