//! The convolution ops (`check::cases::conv`): each case against finite differences and torch;
//! the im2col + GEMM kernels against the naive direct loops (`tensor::conv::naive`) over random
//! geometries, forward and all three gradients in f64; and bit-identical results on 1 and 2
//! threads.

use crate::common;

use common::assert_deterministic;
use dmio::autograd::{Tape, Var};
use dmio::tensor::conv::{naive, tile_len, window, winograd, ConvArgs, ConvGeom};
use dmio::tensor::random::{normal, rng};
use dmio::tensor::Tensor;
use proptest::prelude::*;

op_case_tests!(dmio::check::cases::conv::cases;
    conv2d_3x3_pad1_bias, conv2d_stride2, conv2d_dilation2, conv2d_groups2, conv2d_depthwise,
    conv2d_1x1, conv3d_3x3x3_pad1, conv3d_stride2, conv_transpose2d_4x4_s2_p1,
    conv_transpose2d_output_padding, conv_transpose3d_4x4x4_s2_p1, conv2d_3x3_winograd,
);

/// One random convolution: 2-D or 3-D, normal or transposed. Sizes of the first axis are unused
/// (kept at their neutral values) for 2-D.
#[derive(Clone, Debug)]
struct Problem {
    dims: usize,
    transposed: bool,
    batch: usize,
    groups: usize,
    cin_g: usize,
    cout_g: usize,
    kernel: [usize; 3],
    input: [usize; 3],
    args: ConvArgs<3>,
    seed: u64,
}

impl Problem {
    /// `(x, w)` shapes in the op's own layout (4-D for 2-D ops).
    fn shapes(&self) -> (Vec<usize>, Vec<usize>) {
        let skip = 3 - self.dims;
        let (cin, cout) = (self.groups * self.cin_g, self.groups * self.cout_g);
        // A transposed op's weight is [Cin, Cout/g, k…]; a convolution's [Cout, Cin/g, k…].
        let w_lead = if self.transposed {
            [cin, self.cout_g]
        } else {
            [cout, self.cin_g]
        };
        let x = [[self.batch, cin].as_slice(), &self.input[skip..]].concat();
        let w = [w_lead.as_slice(), &self.kernel[skip..]].concat();
        (x, w)
    }

    /// The geometry the kernels see, from the 5-D shapes.
    fn geom(&self) -> ConvGeom {
        let (x, w) = self.shapes();
        let pad5 = |s: Vec<usize>| {
            let mut out = s[..2].to_vec();
            out.extend(std::iter::repeat_n(1, 5 - s.len()));
            out.extend(&s[2..]);
            out
        };
        if self.transposed {
            ConvGeom::transposed("test", &pad5(x), &pad5(w), &self.args)
        } else {
            ConvGeom::conv("test", &pad5(x), &pad5(w), &self.args)
        }
    }

    /// The op under test, through the tape.
    fn apply(&self, x: &Var<f64>, w: &Var<f64>, b: &Var<f64>) -> Var<f64> {
        let a = &self.args;
        let a2 = ConvArgs::<2> {
            stride: [a.stride[1], a.stride[2]],
            padding: [a.padding[1], a.padding[2]],
            dilation: [a.dilation[1], a.dilation[2]],
            output_padding: [a.output_padding[1], a.output_padding[2]],
            groups: a.groups,
        };
        match (self.dims, self.transposed) {
            (2, false) => x.conv2d(w, Some(b), a2),
            (2, true) => x.conv_transpose2d(w, Some(b), a2),
            (_, false) => x.conv3d(w, Some(b), *a),
            (_, true) => x.conv_transpose3d(w, Some(b), *a),
        }
    }
}

/// Random problems: strides 1–3, padding 0–2, dilation 1–2, kernels 1–4 per axis, groups 1, 2
/// or depthwise, batch 1–2, input sizes 1–7 (raised where the kernel would not fit).
fn problems(dims: usize, transposed: bool) -> impl Strategy<Value = Problem> {
    let axis = (
        1..=4usize,
        1..=3usize,
        0..=2usize,
        1..=2usize,
        1..=7usize,
        0..8usize,
    );
    (
        (1..=2usize, 0..3usize, 1..=3usize, 1..=3usize, 1..=4usize),
        [axis.clone(), axis.clone(), axis],
        any::<u64>(),
    )
        .prop_map(
            move |((batch, group_kind, cin_g, cout_g, depth_c), axes, seed)| {
                let (groups, cin_g, cout_g) = match group_kind {
                    0 => (1, cin_g, cout_g),
                    1 => (2, cin_g, cout_g),
                    _ => (depth_c, 1, cout_g), // depthwise: one input channel per group
                };
                let mut p = Problem {
                    dims,
                    transposed,
                    batch,
                    groups,
                    cin_g,
                    cout_g,
                    kernel: [1; 3],
                    input: [1; 3],
                    args: ConvArgs::new().groups(groups),
                    seed,
                };
                for (a, &(k, s, pad, d, n, op)) in axes.iter().enumerate().skip(3 - dims) {
                    p.kernel[a] = k;
                    p.args.stride[a] = s;
                    p.args.dilation[a] = d;
                    let span = d * (k - 1) + 1;
                    if transposed {
                        p.args.padding[a] = pad;
                        p.args.output_padding[a] = op % s.max(d);
                        // The output (n-1)s + span + op must exceed 2p.
                        let min_n = (2 * pad + 1).saturating_sub(span).div_ceil(s) + 1;
                        p.input[a] = n.max(min_n);
                    } else {
                        p.args.padding[a] = pad;
                        p.input[a] = n.max(span.saturating_sub(2 * pad));
                    }
                }
                p
            },
        )
}

/// `max|a - b| / max(1, max|b|)`.
fn rel_err(a: &Tensor<f64>, b: &Tensor<f64>) -> f64 {
    assert_eq!(a.len(), b.len(), "lengths differ");
    let diff = a
        .data()
        .iter()
        .zip(b.data())
        .fold(0.0_f64, |m, (x, y)| m.max((x - y).abs()));
    diff / b.max_abs().max(1.0)
}

/// Runs the op and its backward through the tape, and the naive loops, and returns the largest
/// relative difference over the output and the three gradients.
fn compare_with_naive(p: &Problem) -> f64 {
    let geom = p.geom();
    let (xs, ws) = p.shapes();
    let channels = if p.transposed { geom.cin } else { geom.cout };
    let mut r = rng(p.seed);
    let (x, w, b) = (
        normal::<f64>(&xs, &mut r),
        normal::<f64>(&ws, &mut r),
        normal::<f64>(&[channels], &mut r),
    );
    let tape = Tape::new();
    let (xv, wv, bv) = (
        tape.leaf(x.clone()),
        tape.leaf(w.clone()),
        tape.leaf(b.clone()),
    );
    let y = p.apply(&xv, &wv, &bv);
    let gy = normal::<f64>(y.shape(), &mut r);
    let grads = y.backward_with(gy.clone());
    let (gx, gw, gb) = (
        grads.get(&xv).expect("gx"),
        grads.get(&wv).expect("gw"),
        grads.get(&bv).expect("gb"),
    );

    let expected_y;
    let (expected_gx, expected_gw);
    if p.transposed {
        // The transposed op is the adjoint of `geom`: its input is the `y` side.
        expected_y = naive::conv_transpose(&x, &w, Some(&b), &geom);
        expected_gx = naive::conv(&gy, &w, None, &geom);
        expected_gw = naive::conv_backward_weight(&gy, &x, &geom);
    } else {
        expected_y = naive::conv(&x, &w, Some(&b), &geom);
        expected_gx = naive::conv_backward_input(&gy, &w, &geom);
        expected_gw = naive::conv_backward_weight(&x, &gy, &geom);
    }
    let expected_gb = (0..channels)
        .map(|c| {
            let per = gy.len() / (p.batch * channels);
            (0..p.batch)
                .map(|n| {
                    gy.data()[(n * channels + c) * per..][..per]
                        .iter()
                        .sum::<f64>()
                })
                .sum::<f64>()
        })
        .collect();
    let expected_gb = Tensor::new(&[channels], expected_gb);
    [
        rel_err(y.value(), &expected_y),
        rel_err(gx, &expected_gx),
        rel_err(gw, &expected_gw),
        rel_err(gb, &expected_gb),
    ]
    .into_iter()
    .fold(0.0, f64::max)
}

const NAIVE_TOLERANCE: f64 = 1e-11;

proptest! {
    #![proptest_config(ProptestConfig { cases: 32, ..ProptestConfig::default() })]

    #[test]
    fn conv2d_matches_naive(p in problems(2, false)) {
        let err = compare_with_naive(&p);
        prop_assert!(err <= NAIVE_TOLERANCE, "error {err:.3e} for {p:?}");
    }

    #[test]
    fn conv3d_matches_naive(p in problems(3, false)) {
        let err = compare_with_naive(&p);
        prop_assert!(err <= NAIVE_TOLERANCE, "error {err:.3e} for {p:?}");
    }

    #[test]
    fn conv_transpose2d_matches_naive(p in problems(2, true)) {
        let err = compare_with_naive(&p);
        prop_assert!(err <= NAIVE_TOLERANCE, "error {err:.3e} for {p:?}");
    }

    #[test]
    fn conv_transpose3d_matches_naive(p in problems(3, true)) {
        let err = compare_with_naive(&p);
        prop_assert!(err <= NAIVE_TOLERANCE, "error {err:.3e} for {p:?}");
    }
}

/// Fixed problems with enough im2col rows that the output spans several im2col tiles, with tile
/// boundaries inside output rows (the stride-1 ones take the window path, which tiles them its
/// own way; see `window_tiles_match_naive`).
#[test]
fn tiled_paths_match_naive() {
    let base = Problem {
        dims: 2,
        transposed: false,
        batch: 1,
        groups: 1,
        cin_g: 1,
        cout_g: 1,
        kernel: [1, 3, 3],
        input: [1; 3],
        args: ConvArgs::new(),
        seed: 7,
    };
    // 2-D problems keep the depth axis neutral.
    let pad_hw = ConvArgs {
        padding: [0, 1, 1],
        ..ConvArgs::new()
    };
    let problems = [
        // 576 rows: tiles of 1792 positions over 50×50, batch 2.
        Problem {
            batch: 2,
            cin_g: 64,
            cout_g: 3,
            input: [1, 50, 50],
            args: pad_hw,
            ..base.clone()
        },
        // Two groups of 288 rows, stride 2 along H.
        Problem {
            groups: 2,
            cin_g: 32,
            cout_g: 2,
            input: [1, 160, 60],
            args: ConvArgs {
                stride: [1, 2, 1],
                ..pad_hw.groups(2)
            },
            ..base.clone()
        },
        // 432 rows: tiles of 2400 positions over 10×16×17.
        Problem {
            dims: 3,
            cin_g: 16,
            cout_g: 2,
            kernel: [3, 3, 3],
            input: [10, 16, 17],
            args: ConvArgs::new().padding(1),
            ..base.clone()
        },
        // Transposed 4×4×4, s2, p1: 32·64 rows, tiles of 512 over 6×10×12 inputs.
        Problem {
            dims: 3,
            transposed: true,
            cin_g: 2,
            cout_g: 32,
            kernel: [4, 4, 4],
            input: [6, 10, 12],
            args: ConvArgs::new().stride(2).padding(1),
            ..base.clone()
        },
    ];
    for p in &problems {
        let geom = p.geom();
        assert!(geom.out_len() > tile_len(&geom), "{p:?} is one tile");
        let err = compare_with_naive(p);
        assert!(err <= NAIVE_TOLERANCE, "error {err:.3e} for {p:?}");
    }
}

/// Fixed stride-1 problems that the window path (`tensor::conv::window`) cuts into several
/// bands along every axis it tiles: planes (the window budget), rows, and columns (outputs wider
/// than `MAX_TILE_COLS`), with dilation, uneven padding, and padding beyond the kernel's reach
/// (whose input gradient is not a stride-1 convolution and takes the col2im path instead).
#[test]
fn window_tiles_match_naive() {
    let base = Problem {
        dims: 2,
        transposed: false,
        batch: 1,
        groups: 1,
        cin_g: 2,
        cout_g: 3,
        kernel: [1, 3, 3],
        input: [1; 3],
        args: ConvArgs::new(),
        seed: 11,
    };
    let problems = [
        // Columns: 530 + 2·2 − 2·4 = 526 output columns, cut in 3; dilation 2 along W.
        Problem {
            kernel: [1, 3, 5],
            input: [1, 9, 530],
            args: ConvArgs {
                padding: [0, 2, 2],
                dilation: [1, 1, 2],
                ..ConvArgs::new()
            },
            ..base.clone()
        },
        // Planes and rows: 3-D, 40 channels per group and 45 columns (windows of few planes
        // and rows: 3 plane bands, 2 row bands), two groups,
        // batch 2, dilation 2 along D.
        Problem {
            dims: 3,
            batch: 2,
            groups: 2,
            cin_g: 40,
            cout_g: 2,
            kernel: [3, 3, 3],
            input: [9, 30, 45],
            args: ConvArgs {
                padding: [2, 1, 0],
                dilation: [2, 1, 1],
                ..ConvArgs::new().groups(2)
            },
            ..base.clone()
        },
        // Padding 2 around a 1×2 kernel: more than the kernel reaches.
        Problem {
            kernel: [1, 1, 2],
            input: [1, 40, 33],
            args: ConvArgs {
                padding: [0, 2, 2],
                ..ConvArgs::new()
            },
            ..base.clone()
        },
    ];
    for p in &problems {
        let geom = p.geom();
        assert!(
            window::applies(&geom),
            "{p:?} does not take the window path"
        );
        let bands = window::tile_bands(&geom);
        let err = compare_with_naive(p);
        assert!(
            err <= NAIVE_TOLERANCE,
            "error {err:.3e} for {p:?} ({bands:?} bands)"
        );
    }
    let bands = |p: &Problem| window::tile_bands(&p.geom());
    assert!(
        bands(&problems[0])[2] > 1,
        "columns {:?}",
        bands(&problems[0])
    );
    assert!(
        bands(&problems[1])[0] > 1,
        "planes {:?}",
        bands(&problems[1])
    );
    assert!(bands(&problems[1])[1] > 1, "rows {:?}", bands(&problems[1]));
}

/// Fixed problems of the Winograd path (`tensor::conv::winograd`: 3×3, stride 1, at least 64
/// channels in and out), forward and all gradients in f64 against the naive loops (its input
/// gradient is again such a convolution; the weight gradient takes the window path): partial
/// tiles at odd output sizes, paddings 0, 1 and 2, several row and column bands, batch 2, and a
/// 3-D convolution with a 1×3×3 kernel (planes convolved one by one).
#[test]
fn winograd_tiles_match_naive() {
    let base = Problem {
        dims: 2,
        transposed: false,
        batch: 1,
        groups: 1,
        cin_g: 64,
        cout_g: 64,
        kernel: [1, 3, 3],
        input: [1; 3],
        args: ConvArgs::new(),
        seed: 13,
    };
    let pad_hw = |p: usize| ConvArgs {
        padding: [0, p, p],
        ..ConvArgs::new()
    };
    let problems = [
        // 9×11 output: the last tile row and column are half outside; batch 2.
        Problem {
            batch: 2,
            input: [1, 9, 11],
            args: pad_hw(1),
            ..base.clone()
        },
        // 4×268 output, no padding: 134 tile columns cut into 3 column bands.
        Problem {
            input: [1, 6, 270],
            args: pad_hw(0),
            ..base.clone()
        },
        // Padding 2 (the input gradient of the padding-0 case): 42×22 output, several row bands.
        Problem {
            cout_g: 80,
            input: [1, 40, 20],
            args: pad_hw(2),
            ..base.clone()
        },
        // 3-D with a 1×3×3 kernel over 3 planes.
        Problem {
            dims: 3,
            cin_g: 72,
            input: [3, 5, 6],
            args: pad_hw(1),
            ..base.clone()
        },
    ];
    for p in &problems {
        let geom = p.geom();
        assert!(
            winograd::applies(&geom),
            "{p:?} does not take the Winograd path"
        );
        let err = compare_with_naive(p);
        assert!(err <= NAIVE_TOLERANCE, "error {err:.3e} for {p:?}");
    }
    let bands = |p: &Problem| winograd::bands(&p.geom());
    assert!(
        bands(&problems[1])[1] > 1,
        "columns {:?}",
        bands(&problems[1])
    );
    assert!(bands(&problems[2])[0] > 1, "rows {:?}", bands(&problems[2]));
}

#[test]
fn deterministic_across_thread_counts() {
    let a2 = ConvArgs::<2>::new;
    let a3 = ConvArgs::<3>::new;
    assert_deterministic(
        "conv2d 1x16x32x48 -> 16",
        &[&[1, 16, 32, 48], &[16, 16, 3, 3], &[16]],
        |x| x[0].conv2d(&x[1], Some(&x[2]), a2().padding(1)),
    );
    assert_deterministic(
        "conv2d 2x64x30x44 -> 64 (Winograd)",
        &[&[2, 64, 30, 44], &[64, 64, 3, 3], &[64]],
        |x| x[0].conv2d(&x[1], Some(&x[2]), a2().padding(1)),
    );
    assert_deterministic(
        "conv2d 1x16x33x47 -> 16, stride 2 (col2im input gradient)",
        &[&[1, 16, 33, 47], &[16, 16, 3, 3], &[16]],
        |x| x[0].conv2d(&x[1], Some(&x[2]), a2().stride(2).padding(1)),
    );
    assert_deterministic(
        "conv_transpose2d 2x16x20x24 -> 8, 4x4 stride 2",
        &[&[2, 16, 20, 24], &[16, 8, 4, 4], &[8]],
        |x| x[0].conv_transpose2d(&x[1], Some(&x[2]), a2().stride(2).padding(1)),
    );
    assert_deterministic(
        "conv2d depthwise, batch 2",
        &[&[2, 32, 24, 40], &[32, 1, 3, 3], &[32]],
        |x| x[0].conv2d(&x[1], Some(&x[2]), a2().padding(1).groups(32)),
    );
    assert_deterministic(
        "conv3d 1x8x12x24x32 -> 8",
        &[&[1, 8, 12, 24, 32], &[8, 8, 3, 3, 3], &[8]],
        |x| x[0].conv3d(&x[1], Some(&x[2]), a3().padding(1)),
    );
    assert_deterministic(
        "conv_transpose3d 1x16x6x12x16 -> 8",
        &[&[1, 16, 6, 12, 16], &[16, 8, 4, 4, 4], &[8]],
        |x| x[0].conv_transpose3d(&x[1], Some(&x[2]), a3().stride(2).padding(1)),
    );
}
