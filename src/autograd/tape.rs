//! The tape: a flat list of recorded ops in creation order, run in reverse by `backward`.
//!
//! Every value produced while a tape is recording is a [`Var`]: its forward value plus, if it depends
//! on a leaf that wants a gradient, the index of its node on the tape. A node holds the indices of
//! its parents and the op's backward closure, which owns exactly the activations that op saved.
//! `backward` pops nodes from the end of the list, so each closure (and what it saved) is dropped
//! as soon as it has run. Nodes are found by index only; nothing is hashed.

use super::param::Param;
use crate::tensor::{Float, Tensor};
use std::cell::RefCell;
use std::rc::Rc;
use std::sync::atomic::{AtomicU64, Ordering};

/// The backward rule of one recorded op: given the gradient of its output and which parents need
/// a gradient, returns one gradient per parent (`None` where not needed).
pub type BackwardFn<T> = Box<dyn FnOnce(&Tensor<T>, &[bool]) -> Vec<Option<Tensor<T>>>>;

struct Node<T: Float> {
    /// Tape index of each parent, or `None` for a constant parent.
    parents: Vec<Option<usize>>,
    /// The op's backward rule; `None` for a leaf.
    backward: Option<BackwardFn<T>>,
    /// For a parameter leaf, where its gradient is accumulated.
    param: Option<Param<T>>,
    /// Shape of the node's value, to check the gradients that arrive.
    shape: Vec<usize>,
}

struct TapeInner<T: Float> {
    id: u64,
    recording: bool,
    nodes: Vec<Node<T>>,
}

/// A recording of differentiable computation. Create one per forward pass.
pub struct Tape<T: Float> {
    inner: Rc<RefCell<TapeInner<T>>>,
}

/// A value in a computation: a tensor and, if it needs a gradient, its node on a tape.
#[derive(Clone)]
pub struct Var<T: Float> {
    value: Rc<Tensor<T>>,
    node: Option<NodeRef<T>>,
}

#[derive(Clone)]
struct NodeRef<T: Float> {
    tape: Rc<RefCell<TapeInner<T>>>,
    index: usize,
}

/// Gradients of the leaves of one backward pass, by leaf.
pub struct Gradients<T: Float> {
    tape_id: u64,
    leaves: Vec<Option<Tensor<T>>>,
}

static NEXT_TAPE_ID: AtomicU64 = AtomicU64::new(0);

impl<T: Float> Tape<T> {
    fn with_recording(recording: bool) -> Self {
        let id = NEXT_TAPE_ID.fetch_add(1, Ordering::Relaxed);
        Self {
            inner: Rc::new(RefCell::new(TapeInner {
                id,
                recording,
                nodes: Vec::new(),
            })),
        }
    }

    /// A tape that records ops for a backward pass.
    pub fn new() -> Self {
        Self::with_recording(true)
    }

    /// An inference tape: leaves and parameters come out as constants, so no op is recorded and no
    /// activation is kept.
    pub fn inference() -> Self {
        Self::with_recording(false)
    }

    /// Number of recorded nodes (leaves and ops).
    pub fn len(&self) -> usize {
        self.inner.borrow().nodes.len()
    }

    /// True if nothing has been recorded.
    pub fn is_empty(&self) -> bool {
        self.len() == 0
    }

    /// A leaf that wants a gradient (an input being differentiated, say).
    pub fn leaf(&self, value: Tensor<T>) -> Var<T> {
        self.push_leaf(Rc::new(value), None)
    }

    /// A parameter as a leaf: its gradient is accumulated into the parameter by `backward`. A
    /// parameter that does not [require a gradient](Param::requires_grad) is a constant instead.
    pub fn param(&self, param: &Param<T>) -> Var<T> {
        match param.requires_grad() {
            true => self.push_leaf(param.shared_value(), Some(param.clone())),
            false => Var {
                value: param.shared_value(),
                node: None,
            },
        }
    }

    fn push_leaf(&self, value: Rc<Tensor<T>>, param: Option<Param<T>>) -> Var<T> {
        let mut inner = self.inner.borrow_mut();
        if !inner.recording {
            return Var { value, node: None };
        }
        let index = inner.nodes.len();
        let shape = value.shape().to_vec();
        inner.nodes.push(Node {
            parents: Vec::new(),
            backward: None,
            param,
            shape,
        });
        Var {
            value,
            node: Some(NodeRef {
                tape: Rc::clone(&self.inner),
                index,
            }),
        }
    }
}

impl<T: Float> Default for Tape<T> {
    fn default() -> Self {
        Self::new()
    }
}

impl<T: Float> Var<T> {
    /// A value that needs no gradient (data, labels, anything not being learned).
    pub fn constant(value: Tensor<T>) -> Self {
        Self {
            value: Rc::new(value),
            node: None,
        }
    }

    /// The forward value.
    pub fn value(&self) -> &Tensor<T> {
        &self.value
    }

    /// The forward value, shared (an op keeps this to reuse it in its backward).
    pub fn shared(&self) -> Rc<Tensor<T>> {
        Rc::clone(&self.value)
    }

    /// Shape of the value.
    pub fn shape(&self) -> &[usize] {
        self.value.shape()
    }

    /// True if this value is on a tape and gradients will flow to it.
    pub fn requires_grad(&self) -> bool {
        self.node.is_some()
    }

    /// Records the result of an op. `backward` receives the output gradient and which of `parents`
    /// need a gradient. If no parent needs one, nothing is recorded and `backward` is dropped.
    pub fn from_op(
        value: impl Into<Rc<Tensor<T>>>,
        parents: &[&Var<T>],
        backward: impl FnOnce(&Tensor<T>, &[bool]) -> Vec<Option<Tensor<T>>> + 'static,
    ) -> Self {
        let value = value.into();
        let Some(tape) = parents
            .iter()
            .find_map(|p| p.node.as_ref())
            .map(|n| Rc::clone(&n.tape))
        else {
            return Self { value, node: None };
        };
        let parent_ids = parents
            .iter()
            .map(|p| {
                p.node.as_ref().map(|n| {
                    assert!(
                        Rc::ptr_eq(&n.tape, &tape),
                        "op: operands were recorded on different tapes"
                    );
                    n.index
                })
            })
            .collect();
        let mut inner = tape.borrow_mut();
        let index = inner.nodes.len();
        let shape = value.shape().to_vec();
        inner.nodes.push(Node {
            parents: parent_ids,
            backward: Some(Box::new(backward)),
            param: None,
            shape,
        });
        drop(inner);
        Self {
            value,
            node: Some(NodeRef { tape, index }),
        }
    }

    /// Backpropagates from a scalar (one-element) value, seeding its gradient with 1.
    pub fn backward(&self) -> Gradients<T> {
        assert_eq!(
            self.value.len(),
            1,
            "backward: output of shape {:?} is not a scalar; use backward_with",
            self.shape()
        );
        self.backward_with(Tensor::ones(self.shape()))
    }

    /// Backpropagates `grad` (same shape as this value) through the tape, consuming it: every node
    /// recorded up to this one runs once in reverse order and releases what it saved. Parameter
    /// gradients are accumulated into the parameters; leaf gradients are returned.
    pub fn backward_with(&self, grad: Tensor<T>) -> Gradients<T> {
        let node = self
            .node
            .as_ref()
            .expect("backward: this value does not depend on any leaf");
        assert_eq!(
            grad.shape(),
            self.shape(),
            "backward: seed gradient shape differs from the output's"
        );
        let (tape_id, mut nodes) = {
            let mut inner = node.tape.borrow_mut();
            (inner.id, std::mem::take(&mut inner.nodes))
        };
        assert!(
            node.index < nodes.len(),
            "backward: the tape was already consumed by an earlier backward"
        );
        nodes.truncate(node.index + 1);
        let mut grads: Vec<Option<Tensor<T>>> = (0..nodes.len()).map(|_| None).collect();
        let mut leaves: Vec<Option<Tensor<T>>> = (0..nodes.len()).map(|_| None).collect();
        grads[node.index] = Some(grad);
        while let Some(node) = nodes.pop() {
            let index = nodes.len();
            let Some(grad) = grads[index].take() else {
                continue;
            };
            match node.backward {
                Some(backward) => {
                    let needs: Vec<bool> = node.parents.iter().map(Option::is_some).collect();
                    let parent_grads = backward(&grad, &needs);
                    for (parent, parent_grad) in node.parents.iter().zip(parent_grads) {
                        if let (Some(p), Some(g)) = (parent, parent_grad) {
                            accumulate(&mut grads[*p], g, &nodes[*p].shape);
                        }
                    }
                }
                None => {
                    if let Some(param) = &node.param {
                        param.accumulate_grad(&grad);
                    }
                    leaves[index] = Some(grad);
                }
            }
        }
        Gradients { tape_id, leaves }
    }
}

/// Adds a gradient into a node's slot (a value used twice receives the sum).
fn accumulate<T: Float>(slot: &mut Option<Tensor<T>>, grad: Tensor<T>, shape: &[usize]) {
    assert_eq!(
        grad.shape(),
        shape,
        "backward: an op returned a gradient of the wrong shape"
    );
    match slot {
        Some(existing) => existing.add_assign(&grad),
        None => *slot = Some(grad),
    }
}

impl<T: Float> Gradients<T> {
    /// The gradient of a leaf, or `None` if no gradient reached it.
    pub fn get(&self, leaf: &Var<T>) -> Option<&Tensor<T>> {
        let node = leaf.node.as_ref()?;
        assert_eq!(
            node.tape.borrow().id,
            self.tape_id,
            "Gradients::get: the leaf belongs to another tape"
        );
        self.leaves.get(node.index)?.as_ref()
    }
}
