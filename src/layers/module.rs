//! Modules: anything that owns named parameters and buffers, listed in PyTorch `state_dict` order.
//!
//! A module is a plain struct of sub-modules, [`Param`]s and [`Buffer`]s; its [`Module::visit`]
//! calls the visitor on each of them in the order PyTorch registers them, so that listing,
//! saving, loading and switching train/eval are generic ([`Module::parameters`],
//! [`Module::state_dict`], [`Module::set_training`]). Names are full state_dict keys fixed at
//! construction by the [`Init`] scope the module was built in. Forward passes take the [`Tape`]
//! they record on; with [`Tape::inference`] nothing is recorded.
//!
//! [`Tape`]: crate::autograd::Tape
//! [`Tape::inference`]: crate::autograd::Tape::inference

use crate::autograd::Param;
use crate::tensor::random::{rng, uniform, SeededRng};
use crate::tensor::{Float, Tensor};
use std::cell::{Cell, Ref, RefCell, RefMut};
use std::collections::BTreeMap;
use std::fmt::Display;
use std::rc::Rc;

/// A named tensor that is state but not learnt (BatchNorm's `running_mean`, `running_var`).
/// Cloning gives another handle to the same buffer.
#[derive(Clone)]
pub struct Buffer<T: Float> {
    inner: Rc<(String, RefCell<Tensor<T>>)>,
}

impl<T: Float> Buffer<T> {
    /// A buffer named `name` (its state_dict key) with an initial value.
    pub fn new(name: impl Into<String>, value: Tensor<T>) -> Self {
        Self {
            inner: Rc::new((name.into(), RefCell::new(value))),
        }
    }

    /// The state_dict name.
    pub fn name(&self) -> &str {
        &self.inner.0
    }

    /// The current value.
    pub fn value(&self) -> Ref<'_, Tensor<T>> {
        self.inner.1.borrow()
    }

    /// The value, for an in-place update.
    pub fn value_mut(&self) -> RefMut<'_, Tensor<T>> {
        self.inner.1.borrow_mut()
    }

    /// Replaces the value; panics if the shape changes.
    pub fn set_value(&self, value: Tensor<T>) {
        assert_eq!(
            value.shape(),
            self.value().shape(),
            "Buffer::set_value: {} changes shape",
            self.name()
        );
        *self.value_mut() = value;
    }
}

/// The train/eval switch of one BatchNorm, with the number of spatial axes it normalises over
/// (2 for BatchNorm2d, 3 for BatchNorm3d) so that IGEV's "freeze the 2-D BatchNorms" can be
/// expressed (spec §18.4).
pub struct ModeSwitch {
    spatial_dims: usize,
    training: Cell<bool>,
}

impl ModeSwitch {
    /// A switch for a BatchNorm over `spatial_dims` axes; modules start in training mode, as in
    /// PyTorch.
    pub fn new(spatial_dims: usize) -> Self {
        Self {
            spatial_dims,
            training: Cell::new(true),
        }
    }

    /// True in training mode (batch statistics, running statistics updated).
    pub fn training(&self) -> bool {
        self.training.get()
    }

    /// Number of spatial axes of the BatchNorm this switch belongs to.
    pub fn spatial_dims(&self) -> usize {
        self.spatial_dims
    }

    /// Sets training (true) or evaluation (false) mode.
    pub fn set(&self, training: bool) {
        self.training.set(training);
    }
}

/// One item a module holds, as [`Module::visit`] presents it.
pub enum Entry<'a, T: Float> {
    /// A learnt parameter.
    Param(&'a Param<T>),
    /// A tensor that is state but not learnt (BatchNorm's running statistics).
    Buffer(&'a Buffer<T>),
    /// A BatchNorm's train/eval switch: no tensor, not saved.
    Mode(&'a ModeSwitch),
    /// A second state_dict name for a tensor another entry owns: PyTorch lists a module that is
    /// registered twice under both names (IGEV's `ResidualBlock`: `norm3` is `downsample.1`,
    /// spec §3.4). Saved under both names; accepted but not required when loading.
    Alias(String, Box<Entry<'a, T>>),
}

impl<T: Float> Entry<'_, T> {
    /// The state_dict name and a copy of the value, for a parameter, buffer or alias.
    pub fn named_value(&self) -> Option<(String, Tensor<T>)> {
        match self {
            Entry::Param(p) => Some((p.name().to_string(), Tensor::clone(&p.value()))),
            Entry::Buffer(b) => Some((b.name().to_string(), b.value().clone())),
            Entry::Mode(_) => None,
            Entry::Alias(name, of) => of.named_value().map(|(_, v)| (name.clone(), v)),
        }
    }
}

/// A tensor of a state_dict: a parameter's or a buffer's value, by name.
pub type StateDict<T> = BTreeMap<String, Tensor<T>>;

/// Something that owns parameters and buffers under PyTorch state_dict names.
pub trait Module<T: Float> {
    /// Calls `f` on every parameter, buffer and BatchNorm mode switch, sub-modules first in
    /// PyTorch's registration order (the order `state_dict()` lists them in).
    fn visit<'a>(&'a self, f: &mut dyn FnMut(Entry<'a, T>));

    /// Every parameter, in state_dict order (the order the optimiser updates them in).
    fn parameters(&self) -> Vec<Param<T>> {
        let mut out = Vec::new();
        self.visit(&mut |e| {
            if let Entry::Param(p) = e {
                out.push(p.clone())
            }
        });
        out
    }

    /// Every buffer, in state_dict order.
    fn buffers(&self) -> Vec<Buffer<T>> {
        let mut out = Vec::new();
        self.visit(&mut |e| {
            if let Entry::Buffer(b) = e {
                out.push(b.clone())
            }
        });
        out
    }

    /// Number of learnable scalars.
    fn parameter_count(&self) -> usize {
        self.parameters().iter().map(|p| p.value().len()).sum()
    }

    /// Switches every BatchNorm to training (`true`) or evaluation (`false`) mode.
    fn set_training(&self, training: bool) {
        self.visit(&mut |e| {
            if let Entry::Mode(m) = e {
                m.set(training)
            }
        });
    }

    /// IGEV's `freeze_bn` (spec §18.4): every 2-D BatchNorm to evaluation mode, the 3-D ones
    /// left as they are.
    fn freeze_batch_norms_2d(&self) {
        self.visit(&mut |e| match e {
            Entry::Mode(m) if m.spatial_dims() == 2 => m.set(false),
            _ => {}
        });
    }

    /// Copies of every parameter and buffer value, by name (aliases included).
    fn state_dict(&self) -> StateDict<T> {
        let mut out = StateDict::new();
        self.visit(&mut |e| out.extend(e.named_value()));
        out
    }
}

impl<T: Float, M: Module<T>> Module<T> for Vec<M> {
    fn visit<'a>(&'a self, f: &mut dyn FnMut(Entry<'a, T>)) {
        self.iter().for_each(|m| m.visit(f));
    }
}

impl<T: Float, M: Module<T>> Module<T> for Option<M> {
    fn visit<'a>(&'a self, f: &mut dyn FnMut(Entry<'a, T>)) {
        if let Some(m) = self {
            m.visit(f)
        }
    }
}

impl<T: Float> Module<T> for Param<T> {
    fn visit<'a>(&'a self, f: &mut dyn FnMut(Entry<'a, T>)) {
        f(Entry::Param(self))
    }
}

impl<T: Float> Module<T> for Buffer<T> {
    fn visit<'a>(&'a self, f: &mut dyn FnMut(Entry<'a, T>)) {
        f(Entry::Buffer(self))
    }
}

/// Where a module is being built: its state_dict name prefix and the seeded generator that all
/// modules of one model draw their initial values from, in construction order. Building the same
/// model from the same seed gives the same bits, in `f32` and `f64` alike (values are drawn in
/// `f64` and rounded).
#[derive(Clone)]
pub struct Init {
    prefix: String,
    rng: Rc<RefCell<SeededRng>>,
}

impl Init {
    /// The root scope of a model built from `seed`.
    pub fn new(seed: u64) -> Self {
        Self {
            prefix: String::new(),
            rng: Rc::new(RefCell::new(rng(seed))),
        }
    }

    /// The scope of a sub-module called `name` (`"update_block"`, `0`, …); shares the generator.
    pub fn sub(&self, name: impl Display) -> Self {
        Self {
            prefix: self.name(name),
            rng: Rc::clone(&self.rng),
        }
    }

    /// The full state_dict name of `leaf` in this scope.
    pub fn name(&self, leaf: impl Display) -> String {
        if self.prefix.is_empty() {
            leaf.to_string()
        } else {
            format!("{}.{leaf}", self.prefix)
        }
    }

    /// A parameter `leaf` with a given value.
    pub fn param<T: Float>(&self, leaf: &str, value: Tensor<T>) -> Param<T> {
        Param::new(self.name(leaf), value)
    }

    /// A buffer `leaf` with a given value.
    pub fn buffer<T: Float>(&self, leaf: &str, value: Tensor<T>) -> Buffer<T> {
        Buffer::new(self.name(leaf), value)
    }

    /// A parameter uniform in `[-bound, bound)`.
    pub fn uniform<T: Float>(&self, leaf: &str, shape: &[usize], bound: f64) -> Param<T> {
        let values = uniform::<f64>(shape, -bound, bound, &mut self.rng.borrow_mut());
        self.param(leaf, values.cast())
    }

    /// PyTorch's default initialisation of a conv or linear weight and of its bias:
    /// `kaiming_uniform_(a = √5)` is uniform in `±gain·√(3/fan_in)` with `gain = √(2/(1 + 5))`,
    /// i.e. `±1/√fan_in`, and the bias rule is the same bound.
    pub fn torch_default<T: Float>(&self, leaf: &str, shape: &[usize], fan_in: usize) -> Param<T> {
        self.uniform(leaf, shape, 1.0 / (fan_in as f64).sqrt())
    }

    /// A normal initialisation `N(0, std²)` (timm's MobileNet convs, IGEV's context encoder).
    pub fn normal<T: Float>(&self, leaf: &str, shape: &[usize], std: f64) -> Param<T> {
        let values = crate::tensor::random::normal::<f64>(shape, &mut self.rng.borrow_mut());
        self.param(leaf, values.map(|v| v * std).cast())
    }

    /// A parameter of zeros.
    pub fn zeros<T: Float>(&self, leaf: &str, shape: &[usize]) -> Param<T> {
        self.param(leaf, Tensor::zeros(shape))
    }

    /// A parameter of ones.
    pub fn ones<T: Float>(&self, leaf: &str, shape: &[usize]) -> Param<T> {
        self.param(leaf, Tensor::ones(shape))
    }
}
