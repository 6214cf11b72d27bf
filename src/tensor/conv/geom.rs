//! The arguments and the shape arithmetic of a convolution (spec §1.1–1.2): one N-d description,
//! [`ConvGeom`], that the 2-D and 3-D ops, normal and transposed, all reduce to.

/// Stride, padding and dilation per spatial axis, output padding (transposed convolutions only)
/// and the number of channel groups, as in `torch.nn.functional.conv{2,3}d` /
/// `conv_transpose{2,3}d`. `N` is the number of spatial axes.
///
/// `ConvArgs::new().stride(2).padding(1)` sets every axis; set the fields for per-axis values,
/// e.g. `ConvArgs { stride: [1, 2], ..ConvArgs::new() }`.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct ConvArgs<const N: usize> {
    /// The step between output positions, per axis (default 1).
    pub stride: [usize; N],
    /// Implicit zero padding on both sides of each axis (default 0).
    pub padding: [usize; N],
    /// The spacing between kernel taps, per axis (default 1).
    pub dilation: [usize; N],
    /// Extra output size on the far side of a transposed convolution; must be 0 for a
    /// convolution, and less than the stride or the dilation of its axis (as in PyTorch).
    pub output_padding: [usize; N],
    /// The number of channel groups; `Cin` and `Cout` must both be multiples of it (default 1).
    pub groups: usize,
}

/// Arguments of a 2-D convolution (axes H, W).
pub type Conv2dArgs = ConvArgs<2>;
/// Arguments of a 3-D convolution (axes D, H, W).
pub type Conv3dArgs = ConvArgs<3>;

impl<const N: usize> Default for ConvArgs<N> {
    fn default() -> Self {
        Self {
            stride: [1; N],
            padding: [0; N],
            dilation: [1; N],
            output_padding: [0; N],
            groups: 1,
        }
    }
}

impl<const N: usize> ConvArgs<N> {
    /// Stride 1, no padding, dilation 1, no output padding, one group.
    pub fn new() -> Self {
        Self::default()
    }

    /// The same stride on every axis.
    pub fn stride(self, s: usize) -> Self {
        Self {
            stride: [s; N],
            ..self
        }
    }

    /// The same zero padding on both sides of every axis.
    pub fn padding(self, p: usize) -> Self {
        Self {
            padding: [p; N],
            ..self
        }
    }

    /// The same dilation on every axis.
    pub fn dilation(self, d: usize) -> Self {
        Self {
            dilation: [d; N],
            ..self
        }
    }

    /// The same output padding on every axis (transposed convolutions).
    pub fn output_padding(self, p: usize) -> Self {
        Self {
            output_padding: [p; N],
            ..self
        }
    }

    /// The number of channel groups (`groups = Cin` is a depthwise convolution).
    pub fn groups(self, groups: usize) -> Self {
        Self { groups, ..self }
    }

    /// The same arguments over three axes: the missing leading axes get stride 1, no padding,
    /// dilation 1 (a 2-D convolution is the depth-1 case of a 3-D one).
    pub fn to_3d(&self) -> ConvArgs<3> {
        assert!(N <= 3, "ConvArgs::to_3d: {N} spatial axes are more than 3");
        let lead = 3 - N;
        let widen = |v: &[usize; N], fill: usize| {
            let mut out = [fill; 3];
            out[lead..].copy_from_slice(v);
            out
        };
        ConvArgs {
            stride: widen(&self.stride, 1),
            padding: widen(&self.padding, 0),
            dilation: widen(&self.dilation, 1),
            output_padding: widen(&self.output_padding, 0),
            groups: self.groups,
        }
    }
}

/// The shapes of one 3-D convolution `y = conv(x, w)`:
/// `x [batch, cin, input]`, `w [cout, cin/groups, kernel]`, `y [batch, cout, output]`, where
/// `y[b, co, o] = Σ_{ci in co's group} Σ_t x[b, ci, o·stride − padding + t·dilation] · w[co, ci, t]`
/// per axis, with `x` zero outside its bounds.
///
/// A transposed convolution is described by the convolution it is the adjoint of: its input is
/// this convolution's `y` side and its output this convolution's `x` side (spec §1.2: output
/// position `o = i·s − p + t·d` receives `x[i]·W[t]`), and its weight `[Cin_T, Cout_T/groups, k]`
/// is exactly `w [cout, cin/groups, k]`.
#[derive(Clone, Debug, PartialEq, Eq)]
pub struct ConvGeom {
    /// Batch size `B`.
    pub batch: usize,
    /// Number of channel groups.
    pub groups: usize,
    /// Input channels of the convolution (the output channels of its transposed form).
    pub cin: usize,
    /// Output channels of the convolution (the input channels of its transposed form).
    pub cout: usize,
    /// Spatial size `[D, H, W]` of the convolution's `x` side.
    pub input: [usize; 3],
    /// Kernel size `[kD, kH, kW]`.
    pub kernel: [usize; 3],
    /// Spatial size `[D, H, W]` of the convolution's `y` side.
    pub output: [usize; 3],
    /// Stride per axis `[D, H, W]`.
    pub stride: [usize; 3],
    /// Zero padding per axis `[D, H, W]`.
    pub padding: [usize; 3],
    /// Dilation per axis `[D, H, W]`.
    pub dilation: [usize; 3],
}

impl ConvGeom {
    /// The geometry of a convolution of `x [B, Cin, D, H, W]` by `w [Cout, Cin/groups, kD, kH,
    /// kW]`; output size `floor((n + 2p − d(k−1) − 1)/s) + 1` per axis. Panics, naming `op` and
    /// both shapes, on any inconsistency.
    pub fn conv(op: &str, x: &[usize], w: &[usize], args: &ConvArgs<3>) -> Self {
        let bad =
            |why: &str| -> ! { panic!("{op}: input {x:?} and weight {w:?} with {args:?}: {why}") };
        check_common(x, w, args).unwrap_or_else(|why| bad(&why));
        if args.output_padding != [0; 3] {
            bad("output padding applies only to transposed convolutions");
        }
        let g = args.groups;
        if x[1] != w[1] * g || !w[0].is_multiple_of(g) {
            bad("channels do not match the weight and the groups");
        }
        let mut output = [0; 3];
        for a in 0..3 {
            let span = args.dilation[a] * (w[2 + a] - 1) + 1;
            let padded = x[2 + a] + 2 * args.padding[a];
            if span > padded {
                bad("the dilated kernel is larger than the padded input");
            }
            output[a] = (padded - span) / args.stride[a] + 1;
        }
        Self::from_parts(x[0], x[1], w, [x[2], x[3], x[4]], output, args)
    }

    /// The geometry of a transposed convolution of `x [B, Cin_T, D, H, W]` by `w [Cin_T,
    /// Cout_T/groups, kD, kH, kW]`; its output `[B, Cout_T, …]` has size
    /// `(n − 1)s − 2p + d(k − 1) + output_padding + 1` per axis. Panics, naming `op` and both
    /// shapes, on any inconsistency.
    pub fn transposed(op: &str, x: &[usize], w: &[usize], args: &ConvArgs<3>) -> Self {
        let bad =
            |why: &str| -> ! { panic!("{op}: input {x:?} and weight {w:?} with {args:?}: {why}") };
        check_common(x, w, args).unwrap_or_else(|why| bad(&why));
        if x[1] != w[0] || !w[0].is_multiple_of(args.groups) {
            bad("channels do not match the weight and the groups");
        }
        let mut input = [0; 3];
        for a in 0..3 {
            let (s, p, d, op_pad) = (
                args.stride[a],
                args.padding[a],
                args.dilation[a],
                args.output_padding[a],
            );
            if op_pad >= s.max(d) {
                bad("output padding must be smaller than the stride or the dilation");
            }
            let full = (x[2 + a] - 1) * s + d * (w[2 + a] - 1) + op_pad + 1;
            if full <= 2 * p {
                bad("the padding leaves an empty output");
            }
            input[a] = full - 2 * p;
        }
        let cin = w[1] * args.groups;
        Self::from_parts(x[0], cin, w, input, [x[2], x[3], x[4]], args)
    }

    fn from_parts(
        batch: usize,
        cin: usize,
        w: &[usize],
        input: [usize; 3],
        output: [usize; 3],
        args: &ConvArgs<3>,
    ) -> Self {
        Self {
            batch,
            groups: args.groups,
            cin,
            cout: w[0],
            input,
            kernel: [w[2], w[3], w[4]],
            output,
            stride: args.stride,
            padding: args.padding,
            dilation: args.dilation,
        }
    }

    /// Input channels per group.
    pub fn cin_g(&self) -> usize {
        self.cin / self.groups
    }

    /// Output channels per group.
    pub fn cout_g(&self) -> usize {
        self.cout / self.groups
    }

    /// Taps of the kernel, `kD·kH·kW`.
    pub fn taps(&self) -> usize {
        self.kernel.iter().product()
    }

    /// Rows of the im2col matrix of one group, `Cin/groups · kD·kH·kW`.
    pub fn col_rows(&self) -> usize {
        self.cin_g() * self.taps()
    }

    /// Input positions per channel, `D·H·W`.
    pub fn in_len(&self) -> usize {
        self.input.iter().product()
    }

    /// Output positions per channel.
    pub fn out_len(&self) -> usize {
        self.output.iter().product()
    }

    /// `[B, Cin, D, H, W]`.
    pub fn x_shape(&self) -> Vec<usize> {
        [[self.batch, self.cin].as_slice(), &self.input].concat()
    }

    /// `[B, Cout, oD, oH, oW]`.
    pub fn y_shape(&self) -> Vec<usize> {
        [[self.batch, self.cout].as_slice(), &self.output].concat()
    }

    /// `[Cout, Cin/groups, kD, kH, kW]`.
    pub fn w_shape(&self) -> Vec<usize> {
        [[self.cout, self.cin_g()].as_slice(), &self.kernel].concat()
    }

    /// True for a 1×1×1 kernel at stride 1 without padding: the im2col matrix is `x` itself.
    pub fn is_pointwise(&self) -> bool {
        self.kernel == [1; 3] && self.stride == [1; 3] && self.padding == [0; 3]
    }
}

/// Checks shared by both constructors: 5-D shapes, positive sizes and arguments.
fn check_common(x: &[usize], w: &[usize], args: &ConvArgs<3>) -> Result<(), String> {
    if x.len() != 5 || w.len() != 5 {
        return Err("expected 5-D input and weight".into());
    }
    if args.groups == 0 || args.stride.contains(&0) || args.dilation.contains(&0) {
        return Err("groups, strides and dilations must be positive".into());
    }
    if x[1..].contains(&0) || w.contains(&0) {
        return Err("channels, sizes and kernel sizes must be positive".into());
    }
    Ok(())
}
