//! Layer cases: the attention modules (spec §10.2, §12.3): the channel self-attention (Restormer
//! MDTA), the gated feed-forward network with both gates, the context-branch module with and
//! without its FFN, and the agent attention on two agent grids (P = 2 on a 3×4 map, P = 3 on a
//! 4×5 map, so that both the adaptive pooling and the bias resizing take overlapping bins).

use super::{built, layer_case, LayerCase};
use crate::check::cases::{input, Domain};
use crate::layers::agent_attention::AgentAttention;
use crate::layers::channel_attention::{ChannelAttention, ContextAttention, Gate, Gdfn};
use crate::tensor::Float;

/// The cases of this family, in a fixed order.
pub fn cases<T: Float>() -> Vec<LayerCase<T>> {
    let any = |s: &[usize]| vec![input(Domain::Any, s)];
    vec![
        layer_case("channel_attention", any(&[2, 8, 3, 4]), |init| {
            built(ChannelAttention::<T>::new(init, 8, 2), |m, tape, x| {
                m.forward(tape, &x[0])
            })
        }),
        layer_case("gdfn_smish", any(&[1, 8, 3, 4]), |init| {
            built(Gdfn::<T>::new(init, 8, Gate::Smish), |m, tape, x| {
                m.forward(tape, &x[0])
            })
        }),
        layer_case("gdfn_gelu", any(&[1, 8, 3, 4]), |init| {
            built(Gdfn::<T>::new(init, 8, Gate::Gelu), |m, tape, x| {
                m.forward(tape, &x[0])
            })
        }),
        layer_case("context_attention", any(&[1, 8, 4, 5]), |init| {
            built(
                ContextAttention::<T>::new(init, 8, 2, false),
                |m, tape, x| m.forward(tape, &x[0]),
            )
        }),
        layer_case("context_attention_ffn", any(&[1, 8, 3, 4]), |init| {
            built(
                ContextAttention::<T>::new(init, 8, 2, true),
                |m, tape, x| m.forward(tape, &x[0]),
            )
        }),
        layer_case("agent_attention_p2", any(&[2, 8, 3, 4]), |init| {
            built(AgentAttention::<T>::new(init, 8, 2, 2), |m, tape, x| {
                m.forward(tape, &x[0])
            })
        }),
        layer_case("agent_attention_p3", any(&[1, 8, 4, 5]), |init| {
            built(AgentAttention::<T>::new(init, 8, 2, 3), |m, tape, x| {
                m.forward(tape, &x[0])
            })
        }),
    ]
}
