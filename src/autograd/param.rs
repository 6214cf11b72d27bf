//! Named parameters: the leaves an optimiser updates.

use crate::tensor::{Float, Tensor};
use std::cell::{Cell, Ref, RefCell};
use std::rc::Rc;

/// A learnable tensor with a name (its PyTorch `state_dict` key) and an accumulated gradient.
/// Cloning gives another handle to the same parameter. A parameter that does not require a
/// gradient (PyTorch's `requires_grad = False`: a frozen module) enters a tape as a constant, so
/// nothing that depends on it alone is recorded or differentiated.
#[derive(Clone)]
pub struct Param<T: Float> {
    inner: Rc<ParamInner<T>>,
}

struct ParamInner<T: Float> {
    name: String,
    value: RefCell<Rc<Tensor<T>>>,
    grad: RefCell<Option<Tensor<T>>>,
    requires_grad: Cell<bool>,
}

impl<T: Float> Param<T> {
    /// A parameter named `name` with an initial value.
    pub fn new(name: impl Into<String>, value: Tensor<T>) -> Self {
        let inner = ParamInner {
            name: name.into(),
            value: RefCell::new(Rc::new(value)),
            grad: RefCell::new(None),
            requires_grad: Cell::new(true),
        };
        Self {
            inner: Rc::new(inner),
        }
    }

    /// The state_dict name.
    pub fn name(&self) -> &str {
        &self.inner.name
    }

    /// True (the default) if a tape records this parameter and `backward` gives it a gradient.
    pub fn requires_grad(&self) -> bool {
        self.inner.requires_grad.get()
    }

    /// Freezes (`false`) or unfreezes (`true`) the parameter for the tapes recorded from now on.
    pub fn set_requires_grad(&self, requires_grad: bool) {
        self.inner.requires_grad.set(requires_grad);
    }

    /// The current value.
    pub fn value(&self) -> Ref<'_, Rc<Tensor<T>>> {
        self.inner.value.borrow()
    }

    /// Replaces the value; panics if the shape changes (a parameter's shape is fixed).
    pub fn set_value(&self, value: Tensor<T>) {
        let old_shape = self.value().shape().to_vec();
        assert_eq!(
            value.shape(),
            old_shape,
            "Param::set_value: {} changes shape",
            self.name()
        );
        *self.inner.value.borrow_mut() = Rc::new(value);
    }

    /// The gradient accumulated since the last [`Param::zero_grad`], if any.
    pub fn grad(&self) -> Option<Tensor<T>> {
        self.inner.grad.borrow().clone()
    }

    /// Rewrites every element of the accumulated gradient (if any) with `f` (gradient clipping).
    pub fn map_grad(&self, f: impl Fn(T) -> T + Sync) {
        if let Some(grad) = self.inner.grad.borrow_mut().as_mut() {
            *grad = grad.map(f);
        }
    }

    /// Forgets the accumulated gradient.
    pub fn zero_grad(&self) {
        *self.inner.grad.borrow_mut() = None;
    }

    pub(super) fn shared_value(&self) -> Rc<Tensor<T>> {
        Rc::clone(&self.inner.value.borrow())
    }

    pub(super) fn accumulate_grad(&self, grad: &Tensor<T>) {
        let mut slot = self.inner.grad.borrow_mut();
        match slot.as_mut() {
            Some(existing) => existing.add_assign(grad),
            None => *slot = Some(grad.clone()),
        }
    }
}

/// Clears the gradients of every parameter in `params`.
pub fn zero_grad<T: Float>(params: &[Param<T>]) {
    params.iter().for_each(Param::zero_grad);
}
