//! The arena backend: tract imports and prepares the graph ([`super::tract::prepare`]: weight
//! casts folded, decluttered, convolutions on [`super::direct_conv`]), then this module walks
//! the typed graph once at load and turns it into a fixed list of steps over one arena, in the
//! manner of TensorFlow Lite Micro:
//!
//! - every activation (and every step's scratch) is a region of one `f32` arena whose offset is
//!   planned at load from liveness, greedily by size (TFLM's `GreedyMemoryPlanner`: the largest
//!   buffer first, each at the lowest offset that overlaps no buffer alive at the same time);
//! - weights are packed once ([`super::gemm::PackedB`] panels, halves where exact; the
//!   direct/Winograd kernels' own packing);
//! - a run writes each step's output into its planned region: no allocation per run (proved by
//!   `tests/zero_alloc_arena_runs.rs`). The kernels' per-thread scratch (tract-linalg's
//!   activation buffer, the convolution row buffers) is sized by [`ArenaModel::warm_up`] on the
//!   thread that runs the model; the inference thread calls it before its first job.
//! - an LSTM (tract's `Scan` around `LstmEpilogue`) runs its body as a sub-plan inside the
//!   parent's arena, from the zero initial state of the graph on every run: no state survives
//!   between runs, without re-spawning anything.
//!
//! An op this module does not run is an error at load naming the op and the node
//! ([`ModelError::Unsupported`]).

use std::path::{Path, PathBuf};
use std::sync::Arc;

use tract_onnx::prelude::*;
use tract_onnx::tract_core::internal::DimLike;
use tract_onnx::tract_core::ops::array::{FiniteReshape, Gather, MultiBroadcastTo, Slice, TypedConcat};
use tract_onnx::tract_core::ops::binary::TypedBinOp;
use tract_onnx::tract_core::ops::change_axes::AxisOp;
use tract_onnx::tract_core::ops::cnn::{Conv, KernelFormat};
use tract_onnx::tract_core::ops::einsum::EinSum;
use tract_onnx::tract_core::ops::element_wise::ElementWiseOp;
use tract_onnx::tract_core::ops::identity::Identity;
use tract_onnx::tract_core::ops::lstm_cell::LstmEpilogue;
use tract_onnx::tract_core::ops::math;
use tract_onnx::tract_core::ops::nn::{DataFormat, Reduce, Reducer};
use tract_onnx::tract_core::ops::scan::{InputMapping, Scan};
use tract_onnx::tract_core::ops::source::TypedSource;
use tract_onnx::tract_core::tract_linalg::element_wise::ElementWise;
use tract_onnx::tract_core::tract_linalg::routines::Func;

use super::backend::ModelError;
use super::direct_conv::{ConvKernel, DirectConvOp};
use super::gemm::{Epilogue, PackedB, Strides};
use super::split::{share, SharedPtr, SplitError, SplitPool};
use super::tract::{prepare, TractOptions};

/// f32s per alignment unit of the arena (64 bytes).
const ALIGN: usize = 16;

/// Where a value lives.
#[derive(Debug, Clone, Copy)]
enum Loc {
    /// A region of the arena, f32 offset.
    Arena(usize),
    /// A constant of the plan.
    Const(usize),
}

#[derive(Debug, Clone)]
struct Value {
    shape: Vec<usize>,
    loc: Loc,
}

impl Value {
    fn len(&self) -> usize {
        self.shape.iter().product()
    }
}

type V = usize;

/// A strided copy: `dst[dst_off + Σ i_d dst_st_d] = src[src_off + Σ i_d src_st_d]`.
#[derive(Debug, Clone)]
struct Copy {
    src: V,
    dst: V,
    src_off: usize,
    dst_off: usize,
    dims: Vec<usize>,
    src_st: Vec<usize>,
    dst_st: Vec<usize>,
}

#[derive(Debug, Clone, Copy, PartialEq, Eq)]
enum Bin {
    Add,
    Sub,
    Mul,
    Div,
    Max,
    Min,
}

enum Step {
    Gemm { a: V, out: V, batch: usize, a_batch: usize, c_batch: usize, m: usize, a_st: Strides, c_st: Strides, b: PackedB, bias: Option<Vec<f32>>, relu: bool },
    DirectConv { input: V, out: V, kernel: Arc<ConvKernel> },
    Conv { input: V, out: V, cols: V, batch: usize, geo: ConvShape, b: PackedB, bias: Vec<f32> },
    Binary { op: Bin, a: V, b: V, out: V, dims: Vec<usize>, a_st: Vec<usize>, b_st: Vec<usize>, o_st: Vec<usize> },
    Unary { f: Box<dyn ElementWise<f32>>, input: V, out: V },
    Copy(Copy),
    Reduce { input: V, out: V, reducer: Reducer, outer: Vec<usize>, outer_st: Vec<usize>, o_st: Vec<usize>, inner: Vec<usize>, inner_st: Vec<usize> },
    Lstm { preact: V, c_prev: V, h: V, c: V, tmp: V, hidden: usize, rows: usize },
    Scan(Box<ScanStep>),
}

#[derive(Debug, Clone, Copy)]
struct ConvShape {
    ic: usize,
    oc: usize,
    kernel: [usize; 2],
    stride: [usize; 2],
    pad: [usize; 2],
    input_hw: [usize; 2],
    output_hw: [usize; 2],
}

struct ScanStep {
    body: Plan,
    /// The body's region in the parent arena.
    region: V,
    iters: usize,
    /// Before the loop: parent value -> body source (state initial values, full inputs).
    init: Vec<(V, V)>,
    /// Per iteration i: parent scan input slice -> body source (axis, parent value, body value).
    scan_in: Vec<(V, usize, V)>,
    /// After each iteration: body state output -> body state source.
    state: Vec<(V, V)>,
    /// After each iteration: body output -> parent scan output slice (axis).
    scan_out: Vec<(V, usize, V)>,
    /// After the loop: body output -> parent output.
    last: Vec<(V, V)>,
}

/// A compiled graph: values, steps, consts and the arena layout.
struct Plan {
    values: Vec<Value>,
    steps: Vec<Step>,
    consts: Vec<Vec<f32>>,
    arena_len: usize,
    inputs: Vec<V>,
    outputs: Vec<V>,
}

fn unsupported(path: &Path, node: &TypedNode, why: impl std::fmt::Display) -> ModelError {
    ModelError::Unsupported { path: path.to_path_buf(), node: node.name.clone(), op: node.op.name().to_string(), detail: why.to_string() }
}

fn strides_of(shape: &[usize]) -> Vec<usize> {
    let mut st = vec![1; shape.len()];
    for d in (0..shape.len().saturating_sub(1)).rev() {
        st[d] = st[d + 1] * shape[d + 1];
    }
    st
}

fn tensor_f32(t: &Tensor) -> TractResult<Vec<f32>> {
    Ok(t.cast_to::<f32>()?.try_as_plain_ram()?.as_slice::<f32>()?.to_vec())
}

/// Builds a [`Plan`] from a typed graph.
struct Builder<'a> {
    path: &'a Path,
    values: Vec<Value>,
    /// Values that are arena-resident, with the step producing them (None: before step 0).
    producer: Vec<Option<usize>>,
    steps: Vec<Step>,
    /// Extra reads of a value by a step (beyond the step's own fields): (step, value).
    consts: Vec<Vec<f32>>,
    /// The constant tensor behind a const value (for packing).
    const_tensors: Vec<Option<Arc<Tensor>>>,
    outlets: std::collections::HashMap<OutletId, V>,
    /// Per input of the node being compiled: no other node (or graph output) reads it.
    sole: Vec<bool>,
}

impl<'a> Builder<'a> {
    fn new(path: &'a Path) -> Self {
        Self { path, values: Vec::new(), producer: Vec::new(), steps: Vec::new(), consts: Vec::new(), const_tensors: Vec::new(), outlets: Default::default(), sole: Vec::new() }
    }

    fn arena_value(&mut self, shape: Vec<usize>) -> V {
        self.values.push(Value { shape, loc: Loc::Arena(usize::MAX) });
        self.producer.push(Some(self.steps.len()));
        self.const_tensors.push(None);
        self.values.len() - 1
    }

    fn const_value(&mut self, t: Arc<Tensor>) -> TractResult<V> {
        self.consts.push(tensor_f32(&t)?);
        self.values.push(Value { shape: t.shape().to_vec(), loc: Loc::Const(self.consts.len() - 1) });
        self.producer.push(None);
        self.const_tensors.push(Some(t));
        Ok(self.values.len() - 1)
    }

    fn konst(&self, v: V) -> Option<&Arc<Tensor>> {
        self.const_tensors[v].as_ref()
    }

    fn push(&mut self, step: Step) {
        self.steps.push(step);
    }

    fn copy_step(&mut self, c: Copy) {
        self.push(Step::Copy(c));
    }

    /// A whole-value copy into a new value of `shape` (same element count).
    fn reshape(&mut self, input: V, shape: Vec<usize>) -> V {
        let out = self.arena_value(shape);
        let len = self.values[input].len();
        self.copy_step(Copy { src: input, dst: out, src_off: 0, dst_off: 0, dims: vec![len], src_st: vec![1], dst_st: vec![1] });
        out
    }

    /// Compile `model`; `given` fixes values of source nodes by input index (a scan body's
    /// constant full inputs), the rest become arena inputs.
    fn compile(&mut self, model: &TypedModel, given: &[Option<Arc<Tensor>>]) -> Result<(), ModelError> {
        let path = self.path;
        let order = model.eval_order().map_err(|e| super::tract::load_err(path, e))?;
        let inputs = model.input_outlets().map_err(|e| super::tract::load_err(path, e))?.to_vec();
        for id in order {
            let node = model.node(id);
            let fact = |o: OutletId| model.outlet_fact(o).map_err(|e| super::tract::load_err(path, e));
            let err = |e: TractError| super::tract::load_err(path, e);
            if node.op_is::<TypedSource>() {
                let ix = inputs.iter().position(|o| o.node == id).ok_or_else(|| unsupported(path, node, "source that is not a graph input"))?;
                let f = fact(OutletId::new(id, 0))?;
                let v = match given.get(ix).cloned().flatten() {
                    Some(t) => self.const_value(t).map_err(err)?,
                    None => {
                        let shape = f.shape.as_concrete().ok_or_else(|| unsupported(path, node, "symbolic input shape"))?.to_vec();
                        let v = self.arena_value(shape);
                        self.producer[v] = None;
                        v
                    }
                };
                self.outlets.insert(OutletId::new(id, 0), v);
                continue;
            }
            // Any output tract knows as a constant is one (consts and folded subgraphs).
            let konsts: Vec<Option<Arc<Tensor>>> = (0..node.outputs.len()).map(|o| fact(OutletId::new(id, o)).map(|f| f.konst.clone())).collect::<Result<_, _>>()?;
            if konsts.iter().all(Option::is_some) {
                for (o, k) in konsts.into_iter().enumerate() {
                    let k = k.unwrap_or_else(|| unreachable!());
                    if k.datum_type().is_float() || k.datum_type().is_integer() {
                        let v = self.const_value(k).map_err(err)?;
                        self.outlets.insert(OutletId::new(id, o), v);
                    }
                }
                continue;
            }
            let mut ins = Vec::with_capacity(node.inputs.len());
            for i in &node.inputs {
                let f = fact(*i)?;
                if f.datum_type != DatumType::F32 && f.konst.is_none() {
                    return Err(unsupported(path, node, format!("input of type {:?} (the arena runs f32)", f.datum_type)));
                }
                ins.push(*self.outlets.get(i).ok_or_else(|| unsupported(path, node, "input not computed"))?);
            }
            let out_shapes: Vec<Vec<usize>> = (0..node.outputs.len())
                .map(|o| fact(OutletId::new(id, o)).and_then(|f| f.shape.as_concrete().map(<[usize]>::to_vec).ok_or_else(|| unsupported(path, node, "symbolic output shape"))))
                .collect::<Result<_, _>>()?;
            // Inputs read by this node alone (a product whose only reader is a ReLU takes it).
            let graph_outputs = model.output_outlets().map_err(err)?;
            let sole: Vec<bool> = node.inputs.iter().map(|i| model.node(i.node).outputs[i.slot].successors.len() == 1 && !graph_outputs.contains(i)).collect();
            self.sole = sole;
            let outs = self.node(node, &ins, &out_shapes)?;
            for (o, v) in outs.into_iter().enumerate() {
                self.outlets.insert(OutletId::new(id, o), v);
            }
        }
        Ok(())
    }

    /// One node: push its steps, return its output values.
    fn node(&mut self, node: &TypedNode, ins: &[V], out_shapes: &[Vec<usize>]) -> Result<Vec<V>, ModelError> {
        let path = self.path;
        let shape = |b: &Self, v: V| b.values[v].shape.clone();
        let out_shape = out_shapes[0].clone();
        let op = &node.op;
        if let Some(d) = op.downcast_ref::<DirectConvOp>() {
            let out = self.arena_value(out_shape);
            self.push(Step::DirectConv { input: ins[0], out, kernel: d.0.clone() });
            return Ok(vec![out]);
        }
        if op.downcast_ref::<FiniteReshape>().is_some() {
            return Ok(vec![self.reshape(ins[0], out_shape)]);
        }
        if op.downcast_ref::<Identity>().is_some() {
            return Ok(vec![ins[0]]);
        }
        if let Some(axis_op) = op.downcast_ref::<AxisOp>() {
            if let AxisOp::Move(from, to) = *axis_op {
                let in_shape = shape(self, ins[0]);
                let st = strides_of(&in_shape);
                let mut perm: Vec<usize> = (0..in_shape.len()).collect();
                let a = perm.remove(from);
                perm.insert(to, a);
                let out = self.arena_value(out_shape.clone());
                let dims: Vec<usize> = perm.iter().map(|&p| in_shape[p]).collect();
                let src_st: Vec<usize> = perm.iter().map(|&p| st[p]).collect();
                self.copy_step(Copy { src: ins[0], dst: out, src_off: 0, dst_off: 0, dst_st: strides_of(&dims), dims, src_st });
                return Ok(vec![out]);
            }
            return Ok(vec![self.reshape(ins[0], out_shape)]);
        }
        if let Some(s) = op.downcast_ref::<Slice>() {
            let (start, end) = (s.start.to_usize(), s.end.to_usize());
            let (Ok(start), Ok(_)) = (start, end) else { return Err(unsupported(path, node, "symbolic slice bounds")) };
            let in_shape = shape(self, ins[0]);
            let st = strides_of(&in_shape);
            let out = self.arena_value(out_shape.clone());
            self.copy_step(Copy { src: ins[0], dst: out, src_off: start * st[s.axis], dst_off: 0, dst_st: strides_of(&out_shape), dims: out_shape, src_st: st });
            return Ok(vec![out]);
        }
        if let Some(c) = op.downcast_ref::<TypedConcat>() {
            let out = self.arena_value(out_shape.clone());
            let dst_st = strides_of(&out_shape);
            let mut at = 0;
            for &i in ins {
                let s = shape(self, i);
                let n = s[c.axis];
                self.copy_step(Copy { src: i, dst: out, src_off: 0, dst_off: at * dst_st[c.axis], src_st: strides_of(&s), dims: s, dst_st: dst_st.clone() });
                at += n;
            }
            return Ok(vec![out]);
        }
        if op.downcast_ref::<MultiBroadcastTo>().is_some() {
            let out = self.arena_value(out_shape.clone());
            let src_st = broadcast_strides(&shape(self, ins[0]), &out_shape);
            self.copy_step(Copy { src: ins[0], dst: out, src_off: 0, dst_off: 0, dst_st: strides_of(&out_shape), dims: out_shape, src_st });
            return Ok(vec![out]);
        }
        if let Some(g) = op.downcast_ref::<Gather>() {
            let Some(idx) = self.konst(ins[1]).cloned() else { return Err(unsupported(path, node, "indices that are not constant")) };
            let idx = idx.cast_to::<i64>().map_err(|e| super::tract::load_err(path, e))?.try_as_plain_ram().and_then(|p| p.as_slice::<i64>().map(<[i64]>::to_vec)).map_err(|e| super::tract::load_err(path, e))?;
            let in_shape = shape(self, ins[0]);
            let st = strides_of(&in_shape);
            let out = self.arena_value(out_shape.clone());
            let n = in_shape[g.axis] as i64;
            let outer: Vec<usize> = in_shape[..g.axis].to_vec();
            let inner: Vec<usize> = in_shape[g.axis + 1..].to_vec();
            let outer_len: usize = outer.iter().product();
            let inner_len: usize = inner.iter().product();
            let out_outer_st = idx.len() * inner_len;
            let mut idx = idx;
            for i in idx.iter_mut() {
                if *i < 0 {
                    *i += n;
                }
                if !(0..n).contains(i) {
                    return Err(unsupported(path, node, format!("index {i} out of 0..{n}")));
                }
            }
            let outer_st = if g.axis == 0 { 0 } else { st[g.axis - 1] };
            // Indices in an even step (a slice, or a mirror's reversal): one strided copy, with
            // the step as a two's-complement stride, instead of one copy per index.
            if let [first, second, ..] = idx[..] {
                let step = second - first;
                if idx.windows(2).all(|w| w[1] - w[0] == step) {
                    let st_axis = (step * st[g.axis] as i64) as usize;
                    let (dims, src_st, dst_st) = if inner_len == 1 {
                        (vec![outer_len, idx.len()], vec![outer_st, st_axis], vec![out_outer_st, 1])
                    } else {
                        (vec![outer_len, idx.len(), inner_len], vec![outer_st, st_axis, 1], vec![out_outer_st, inner_len, 1])
                    };
                    self.copy_step(Copy { src: ins[0], dst: out, src_off: first as usize * st[g.axis], dst_off: 0, dims, src_st, dst_st });
                    return Ok(vec![out]);
                }
            }
            for (j, &i) in idx.iter().enumerate() {
                self.copy_step(Copy {
                    src: ins[0],
                    dst: out,
                    src_off: i as usize * st[g.axis],
                    dst_off: j * inner_len,
                    dims: vec![outer_len, inner_len],
                    src_st: vec![outer_st, 1],
                    dst_st: vec![out_outer_st, 1],
                });
            }
            return Ok(vec![out]);
        }
        if let Some(bin) = op.downcast_ref::<TypedBinOp>() {
            let m = &bin.0;
            let kind = if m.is::<math::Add>() {
                Bin::Add
            } else if m.is::<math::Sub>() {
                Bin::Sub
            } else if m.is::<math::Mul>() {
                Bin::Mul
            } else if m.is::<math::Div>() {
                Bin::Div
            } else if m.is::<math::Max>() {
                Bin::Max
            } else if m.is::<math::Min>() {
                Bin::Min
            } else {
                return Err(unsupported(path, node, format!("binary op {}", m.name())));
            };
            // ReLU right after a product: fused into the product's store.
            if kind == Bin::Max {
                for (k, (x, other)) in [(ins[0], ins[1]), (ins[1], ins[0])].into_iter().enumerate() {
                    let zero = self.konst(other).is_some_and(|k| k.len() == 1) && self.consts[const_ix(&self.values[other])][0] == 0.0;
                    if zero && self.sole.get(k).copied().unwrap_or(false) && self.values[x].shape == out_shape && self.fuse_relu(x) {
                        return Ok(vec![x]);
                    }
                }
            }
            let out = self.arena_value(out_shape.clone());
            let a_st = broadcast_strides(&shape(self, ins[0]), &out_shape);
            let b_st = broadcast_strides(&shape(self, ins[1]), &out_shape);
            self.push(Step::Binary { op: kind, a: ins[0], b: ins[1], out, o_st: strides_of(&out_shape), dims: out_shape, a_st, b_st });
            return Ok(vec![out]);
        }
        if let Some(ew) = op.downcast_ref::<ElementWiseOp>() {
            let name = ew.0.name();
            let f = match name.as_str() {
                "Sigmoid" => Func::Sigmoid.ew_f32(),
                "Tanh" => Func::Tanh.ew_f32(),
                _ => return Err(unsupported(path, node, format!("element-wise {name}"))),
            }
            .map_err(|e| super::tract::load_err(path, e))?;
            let out = self.arena_value(out_shape);
            self.push(Step::Unary { f, input: ins[0], out });
            return Ok(vec![out]);
        }
        if let Some(r) = op.downcast_ref::<Reduce>() {
            if !matches!(r.reducer, Reducer::Sum | Reducer::Mean | Reducer::Max | Reducer::Min) {
                return Err(unsupported(path, node, format!("reducer {:?}", r.reducer)));
            }
            let in_shape = shape(self, ins[0]);
            let st = strides_of(&in_shape);
            let (mut outer, mut outer_st, mut inner, mut inner_st) = (vec![], vec![], vec![], vec![]);
            for d in 0..in_shape.len() {
                if r.axes.contains(&d) {
                    inner.push(in_shape[d]);
                    inner_st.push(st[d]);
                } else {
                    outer.push(in_shape[d]);
                    outer_st.push(st[d]);
                }
            }
            let out = self.arena_value(out_shape);
            self.push(Step::Reduce { input: ins[0], out, reducer: r.reducer, o_st: strides_of(&outer), outer, outer_st, inner, inner_st });
            return Ok(vec![out]);
        }
        if let Some(e) = op.downcast_ref::<LstmEpilogue>() {
            let c_shape = shape(self, ins[1]);
            let rows = c_shape.iter().product::<usize>() / e.hidden;
            if self.values[ins[0]].len() != rows * 4 * e.hidden {
                return Err(unsupported(path, node, "a broadcast pre-activation"));
            }
            let tmp = self.arena_value(vec![rows * 4 * e.hidden]);
            let h = self.arena_value(out_shapes[0].clone());
            let c = self.arena_value(out_shapes[1].clone());
            self.push(Step::Lstm { preact: ins[0], c_prev: ins[1], h, c, tmp, hidden: e.hidden, rows });
            return Ok(vec![h, c]);
        }
        if let Some(e) = op.downcast_ref::<EinSum>() {
            return self.einsum(node, e, ins, out_shape).map(|v| vec![v]);
        }
        if let Some(c) = op.downcast_ref::<Conv>() {
            return self.conv(node, c, ins, out_shape).map(|v| vec![v]);
        }
        if let Some(s) = op.downcast_ref::<Scan>() {
            return self.scan(node, s, ins, out_shapes);
        }
        Err(unsupported(path, node, "no arena kernel for this op (run this model with backend = \"tract\")"))
    }

    /// Mark the product that wrote `v` (if it is the last step and its only output) to apply
    /// ReLU.
    fn fuse_relu(&mut self, v: V) -> bool {
        match self.steps.last_mut() {
            Some(Step::Gemm { out, relu, .. }) if *out == v && !*relu => {
                *relu = true;
                true
            }
            _ => false,
        }
    }

    /// A two-operand einsum with one constant operand: per batch index a product
    /// `[m, k] x [k, n]`, each role at most one axis of size > 1 (and at most one batch axis).
    fn einsum(&mut self, node: &TypedNode, e: &EinSum, ins: &[V], out_shape: Vec<usize>) -> Result<V, ModelError> {
        let path = self.path;
        if ins.len() != 2 || e.q_params.is_some() || e.operating_dt != DatumType::F32 {
            return Err(unsupported(path, node, "einsum other than a float product of two operands"));
        }
        let (x, w, w_ix) = match (self.konst(ins[0]).is_some(), self.konst(ins[1]).is_some()) {
            (false, true) => (ins[0], ins[1], 1),
            (true, false) => (ins[1], ins[0], 0),
            _ => return Err(unsupported(path, node, "product with no (or two) constant operands")),
        };
        let x_ix = 1 - w_ix;
        let (xs, ws) = (self.values[x].shape.clone(), self.values[w].shape.clone());
        let (x_st, w_st, o_st) = (strides_of(&xs), strides_of(&ws), strides_of(&out_shape));
        // Roles: m (x and out), n (w and out), k (x and w); (size, stride, stride) per axis.
        let (mut ms, mut ns, mut ks) = (Vec::new(), Vec::new(), Vec::new());
        for axis in e.axes.iter_all_axes() {
            if axis.inputs[x_ix].len() > 1 || axis.inputs[w_ix].len() > 1 || axis.outputs[0].len() > 1 {
                return Err(unsupported(path, node, "repeated axis"));
            }
            let (xi, wi, oi) = (axis.inputs[x_ix].first().copied(), axis.inputs[w_ix].first().copied(), axis.outputs[0].first().copied());
            let size = xi.map(|i| xs[i]).or(wi.map(|i| ws[i])).or(oi.map(|i| out_shape[i])).unwrap_or(1);
            if size == 1 {
                continue;
            }
            match (xi, wi, oi) {
                (Some(xi), None, Some(oi)) => ms.push((size, x_st[xi], o_st[oi])),
                (None, Some(wi), Some(oi)) => ns.push((size, w_st[wi], o_st[oi])),
                (Some(xi), Some(wi), None) => ks.push((size, x_st[xi], w_st[wi])),
                // A batch axis through the constant operand: not in the shipped models.
                (Some(_), Some(_), Some(_)) => return Err(unsupported(path, node, "batch axis through the constant operand")),
                _ => return Err(unsupported(path, node, "axis summed outside a product")),
            }
        }
        // Two row axes that do not nest (a transpose folded into the product): the outer one
        // (by output stride) becomes a loop of products.
        let mut batch = (1, 0, 0);
        if ms.len() == 2 && merge(ms.clone()).is_none() {
            ms.sort_by_key(|a| a.2);
            batch = ms.pop().unwrap_or((1, 0, 0));
        }
        let (Some(m), Some(n), Some(k)) = (merge(ms), merge(ns), merge(ks)) else {
            return Err(unsupported(path, node, "axes of one role of the product that do not merge into one strided axis"));
        };
        let wt = self.konst(w).cloned().unwrap_or_else(|| unreachable!());
        let wv = tensor_f32(&wt).map_err(|e| super::tract::load_err(path, e))?;
        let packed = PackedB::pack(&wv, k.0, n.0, Strides { row: k.2, col: n.1 });
        let out = self.arena_value(out_shape);
        self.push(Step::Gemm {
            a: x,
            out,
            batch: batch.0,
            a_batch: batch.1,
            c_batch: batch.2,
            m: m.0,
            a_st: Strides { row: m.1, col: k.1 },
            c_st: Strides { row: m.2, col: n.2 },
            b: packed,
            bias: None,
            relu: false,
        });
        Ok(out)
    }

    /// A float NCHW/OIHW convolution of group 1 with constant kernel and bias: im2col rows
    /// (`[ho * wo][ic * kh * kw]`, in the arena) times the packed kernel, per image.
    fn conv(&mut self, node: &TypedNode, c: &Conv, ins: &[V], out_shape: Vec<usize>) -> Result<V, ModelError> {
        let path = self.path;
        let spec = &c.pool_spec;
        if c.q_params.is_some() || c.group != 1 || c.kernel_fmt != KernelFormat::OIHW || spec.data_format != DataFormat::NCHW || spec.rank() != 2 || ins.len() != 3 {
            return Err(unsupported(path, node, "convolution other than float NCHW, OIHW, group 1, 2-D"));
        }
        if spec.dilations().iter().any(|&d| d != 1) {
            return Err(unsupported(path, node, "dilated convolution"));
        }
        let (Some(kernel), Some(bias)) = (self.konst(ins[1]).cloned(), self.konst(ins[2]).cloned()) else {
            return Err(unsupported(path, node, "kernel or bias not constant"));
        };
        let in_shape = self.values[ins[0]].shape.clone();
        let [batch, ic, h, w] = in_shape[..] else { return Err(unsupported(path, node, "input not 4-D")) };
        let pads = spec.computed_padding(&[h, w]);
        let geo = ConvShape {
            ic,
            oc: spec.output_channels,
            kernel: [spec.kernel_shape[0], spec.kernel_shape[1]],
            stride: [spec.stride(0), spec.stride(1)],
            pad: [pads[0].pad_before, pads[1].pad_before],
            input_hw: [h, w],
            output_hw: [pads[0].convoluted, pads[1].convoluted],
        };
        let kk = ic * geo.kernel[0] * geo.kernel[1];
        let kv = tensor_f32(&kernel).map_err(|e| super::tract::load_err(path, e))?;
        let mut bv = tensor_f32(&bias).map_err(|e| super::tract::load_err(path, e))?;
        if bv.len() == 1 {
            bv = vec![bv[0]; geo.oc];
        }
        if kv.len() != geo.oc * kk || bv.len() != geo.oc {
            return Err(unsupported(path, node, "kernel or bias size disagrees with the geometry"));
        }
        // Kernel OIHW = [oc][kk]: B[kk][oc] = kernel[oc * kk + kk].
        let b = PackedB::pack(&kv, kk, geo.oc, Strides { row: 1, col: kk });
        let cols = self.arena_value(vec![geo.output_hw[0] * geo.output_hw[1] * kk]);
        let out = self.arena_value(out_shape);
        self.push(Step::Conv { input: ins[0], out, cols, batch, geo, b, bias: bv });
        Ok(out)
    }

    fn scan(&mut self, node: &TypedNode, s: &Scan, ins: &[V], out_shapes: &[Vec<usize>]) -> Result<Vec<V>, ModelError> {
        let path = self.path;
        if s.skip != 0 {
            return Err(unsupported(path, node, "scan with skip"));
        }
        let mut iters = None;
        let mut given = Vec::new();
        for (ix, m) in s.input_mapping.iter().enumerate() {
            match m {
                InputMapping::Scan(info) => {
                    if info.chunk != 1 {
                        return Err(unsupported(path, node, format!("scan chunk {}", info.chunk)));
                    }
                    iters = Some(self.values[ins[ix]].shape[info.axis]);
                    given.push(None);
                }
                InputMapping::Full => given.push(self.konst(ins[ix]).cloned()),
                InputMapping::State => given.push(None),
            }
        }
        let Some(iters) = iters else { return Err(unsupported(path, node, "scan without a scanned input")) };
        let mut sub = Builder::new(path);
        sub.compile(&s.body, &given)?;
        let body_inputs: Vec<V> = s.body.input_outlets().map_err(|e| super::tract::load_err(path, e))?.iter().map(|o| sub.outlets[o]).collect();
        let body_outputs: Vec<V> = s.body.output_outlets().map_err(|e| super::tract::load_err(path, e))?.iter().map(|o| sub.outlets[o]).collect();
        let body = sub.finish(body_inputs.clone(), body_outputs.clone());
        let region = self.arena_value(vec![body.arena_len.max(1)]);
        let outs: Vec<V> = out_shapes.iter().map(|s| self.arena_value(s.clone())).collect();
        let (mut init, mut scan_in, mut state, mut scan_out, mut last) = (vec![], vec![], vec![], vec![], vec![]);
        let mut state_inputs = Vec::new();
        for (ix, m) in s.input_mapping.iter().enumerate() {
            let bv = body_inputs[ix];
            match m {
                InputMapping::Scan(info) => scan_in.push((ins[ix], info.axis, bv)),
                InputMapping::State => {
                    init.push((ins[ix], bv));
                    state_inputs.push(bv);
                }
                InputMapping::Full => {
                    if matches!(body.values[bv].loc, Loc::Arena(_)) {
                        init.push((ins[ix], bv));
                    }
                }
            }
        }
        let mut next_state = 0;
        for (ix, m) in s.output_mapping.iter().enumerate() {
            let bv = body_outputs[ix];
            if m.state {
                let Some(&sv) = state_inputs.get(next_state) else { return Err(unsupported(path, node, "state output without state input")) };
                state.push((bv, sv));
                next_state += 1;
            }
            if let Some((slot, info)) = m.scan {
                if info.chunk != 1 {
                    return Err(unsupported(path, node, format!("scan output chunk {}", info.chunk)));
                }
                scan_out.push((bv, info.axis, outs[slot]));
            }
            if let Some(slot) = m.last_value_slot {
                last.push((bv, outs[slot]));
            }
        }
        self.push(Step::Scan(Box::new(ScanStep { body, region, iters, init, scan_in, state, scan_out, last })));
        Ok(outs)
    }

    /// Plan the arena: liveness of every arena value, then greedy placement by size.
    fn finish(self, inputs: Vec<V>, outputs: Vec<V>) -> Plan {
        let n_steps = self.steps.len();
        let mut first: Vec<usize> = self.producer.iter().map(|p| p.unwrap_or(0)).collect();
        let mut last = first.clone();
        let touch = |v: V, at: usize, first: &mut Vec<usize>, last: &mut Vec<usize>| {
            first[v] = first[v].min(at);
            last[v] = last[v].max(at);
        };
        for (at, step) in self.steps.iter().enumerate() {
            for v in step_values(step) {
                touch(v, at, &mut first, &mut last);
            }
        }
        // Inputs live through the whole run (a scan body's state sources are written after
        // it, while its outputs are still read).
        for &v in &inputs {
            first[v] = 0;
            last[v] = n_steps;
        }
        for &v in &outputs {
            last[v] = n_steps;
        }
        let mut values = self.values;
        let mut order: Vec<V> = (0..values.len()).filter(|&v| matches!(values[v].loc, Loc::Arena(_))).collect();
        order.sort_by_key(|&v| (std::cmp::Reverse(values[v].len()), v));
        let mut placed: Vec<(usize, usize, V)> = Vec::new(); // (offset, len, value)
        let mut arena_len = 0;
        for v in order {
            let len = values[v].len().div_ceil(ALIGN).max(1) * ALIGN;
            let mut live: Vec<(usize, usize)> = placed.iter().filter(|&&(_, _, u)| first[u] <= last[v] && first[v] <= last[u]).map(|&(o, l, _)| (o, l)).collect();
            live.sort_unstable();
            let mut offset = 0;
            for (o, l) in live {
                if offset + len <= o {
                    break;
                }
                offset = offset.max(o + l);
            }
            values[v].loc = Loc::Arena(offset);
            arena_len = arena_len.max(offset + len);
            placed.push((offset, len, v));
        }
        Plan { values, steps: self.steps, consts: self.consts, arena_len, inputs, outputs }
    }
}

/// Merge axes `(size, stride a, stride b)` of one product role into one, when they are
/// nested in both operands (outer stride = inner stride x inner size). None if they are not.
fn merge(mut axes: Vec<(usize, usize, usize)>) -> Option<(usize, usize, usize)> {
    axes.sort_by_key(|a| std::cmp::Reverse((a.1, a.2)));
    let Some(mut acc) = axes.pop() else { return Some((1, 0, 0)) };
    while let Some(outer) = axes.pop() {
        if outer.1 != acc.1 * acc.0 || outer.2 != acc.2 * acc.0 {
            return None;
        }
        acc = (acc.0 * outer.0, acc.1, acc.2);
    }
    Some(acc)
}

fn const_ix(v: &Value) -> usize {
    match v.loc {
        Loc::Const(i) => i,
        Loc::Arena(_) => usize::MAX,
    }
}

/// Strides of `shape` broadcast (numpy rules, aligned at the right) to `out`.
fn broadcast_strides(shape: &[usize], out: &[usize]) -> Vec<usize> {
    let st = strides_of(shape);
    let lead = out.len() - shape.len();
    (0..out.len()).map(|d| if d < lead || shape[d - lead] == 1 { 0 } else { st[d - lead] }).collect()
}

/// Every value a step reads or writes.
fn step_values(step: &Step) -> Vec<V> {
    match step {
        Step::Gemm { a, out, .. } => vec![*a, *out],
        Step::DirectConv { input, out, .. } => vec![*input, *out],
        Step::Conv { input, out, cols, .. } => vec![*input, *out, *cols],
        Step::Binary { a, b, out, .. } => vec![*a, *b, *out],
        Step::Unary { input, out, .. } => vec![*input, *out],
        Step::Copy(c) => vec![c.src, c.dst],
        Step::Reduce { input, out, .. } => vec![*input, *out],
        Step::Lstm { preact, c_prev, h, c, tmp, .. } => vec![*preact, *c_prev, *h, *c, *tmp],
        Step::Scan(s) => {
            let mut v = vec![s.region];
            v.extend(s.init.iter().map(|p| p.0));
            v.extend(s.scan_in.iter().map(|p| p.0));
            v.extend(s.scan_out.iter().map(|p| p.2));
            v.extend(s.last.iter().map(|p| p.1));
            v
        }
    }
}

/// Visit every index of `dims` with the offsets along each stride set; the innermost
/// dimension is passed whole to `f(offsets, inner_len)`.
/// `out = f(a, b)` element-wise over `dims` at the three strides (innermost contiguous or
/// broadcast runs get their own loops).
///
/// # Safety
/// The pointers hold every element the strides reach over `dims`; `out` overlaps neither input
/// except element for element.
#[inline(always)]
unsafe fn binary(args: (*mut f32, *mut f32, *mut f32, &[usize], [&[usize]; 3]), f: impl Fn(f32, f32) -> f32) {
    let (pa, pb, po, dims, st) = args;
    let inner = dims.len().saturating_sub(1);
    let (sa, sb) = (st[0].get(inner).copied().unwrap_or(0), st[1].get(inner).copied().unwrap_or(0));
    for_each_run(dims, st, |[oa, ob, oo], n| unsafe {
        let o = std::slice::from_raw_parts_mut(po.add(oo), n);
        match (sa, sb) {
            (1, 1) => {
                let (x, y) = (std::slice::from_raw_parts(pa.add(oa), n), std::slice::from_raw_parts(pb.add(ob), n));
                for ((o, x), y) in o.iter_mut().zip(x).zip(y) {
                    *o = f(*x, *y);
                }
            }
            (1, 0) => {
                let (x, y) = (std::slice::from_raw_parts(pa.add(oa), n), *pb.add(ob));
                for (o, x) in o.iter_mut().zip(x) {
                    *o = f(*x, y);
                }
            }
            (0, 1) => {
                let (x, y) = (*pa.add(oa), std::slice::from_raw_parts(pb.add(ob), n));
                for (o, y) in o.iter_mut().zip(y) {
                    *o = f(x, *y);
                }
            }
            _ => {
                for (i, o) in o.iter_mut().enumerate() {
                    *o = f(*pa.add(oa + i * sa), *pb.add(ob + i * sb));
                }
            }
        }
    });
}

fn for_each_run<const N: usize>(dims: &[usize], strides: [&[usize]; N], mut f: impl FnMut([usize; N], usize)) {
    if dims.is_empty() {
        f([0; N], 1);
        return;
    }
    let last = dims.len() - 1;
    let outer = &dims[..last];
    if outer.iter().any(|&d| d == 0) || dims[last] == 0 {
        return;
    }
    let mut idx = [0usize; 8];
    let mut offs = [0usize; N];
    loop {
        f(offs, dims[last]);
        // Increment the outer index (little-endian from the right).
        let mut d = outer.len();
        loop {
            if d == 0 {
                return;
            }
            d -= 1;
            idx[d] += 1;
            for (o, st) in offs.iter_mut().zip(strides.iter()) {
                // wrapping: a copy's stride may be negative in two's complement (a reversed gather)
                *o = o.wrapping_add(st[d]);
            }
            if idx[d] < outer[d] {
                break;
            }
            for (o, st) in offs.iter_mut().zip(strides.iter()) {
                *o = o.wrapping_sub(st[d].wrapping_mul(outer[d]));
            }
            idx[d] = 0;
        }
    }
}

impl Plan {
    fn ptr(&self, base: *mut f32, v: V) -> *mut f32 {
        match self.values[v].loc {
            // SAFETY (of the offset): the arena holds arena_len f32s from base.
            Loc::Arena(o) => unsafe { base.add(o) },
            Loc::Const(i) => self.consts[i].as_ptr().cast_mut(),
        }
    }

    /// Run every step on the arena at `base`.
    ///
    /// # Safety
    /// `base` holds `arena_len` f32s; inputs are filled. Steps write only arena values, and
    /// the planner gave every value alive at a step its own region.
    unsafe fn run(&self, base: *mut f32, padded: &mut Vec<f32>, pool: Option<&SplitPool>) -> Result<(), String> {
        for step in &self.steps {
            unsafe { self.run_step(step, base, padded, pool)? };
        }
        Ok(())
    }

    unsafe fn run_step(&self, step: &Step, base: *mut f32, padded: &mut Vec<f32>, pool: Option<&SplitPool>) -> Result<(), String> {
        let p = |v: V| self.ptr(base, v);
        let len = |v: V| self.values[v].len();
        unsafe {
            match step {
                Step::Gemm { a, out, batch, a_batch, c_batch, m, a_st, c_st, b, bias, relu } => {
                    for bi in 0..*batch {
                        gemm(pool, b, *m, p(*a).add(bi * a_batch), *a_st, p(*out).add(bi * c_batch), *c_st, Epilogue { bias: bias.as_deref(), relu: *relu });
                    }
                }
                Step::DirectConv { input, out, kernel } => {
                    let x = std::slice::from_raw_parts(p(*input), len(*input));
                    let y = std::slice::from_raw_parts_mut(p(*out), len(*out));
                    kernel.run(x, y, padded);
                }
                Step::Conv { input, out, cols, batch, geo, b, bias } => {
                    let pixels = geo.output_hw[0] * geo.output_hw[1];
                    let (col, x0, y0) = (SharedPtr(p(*cols)), SharedPtr(p(*input)), SharedPtr(p(*out)));
                    let [h, w] = geo.input_hw;
                    for n in 0..*batch {
                        let (xn, yn) = (x0.get().add(n * geo.ic * h * w), y0.get().add(n * geo.oc * pixels));
                        match pool {
                            // each thread gathers and multiplies its own output pixels (the rows of
                            // the im2col matrix it wrote stay in its cache)
                            Some(pool) if pixels >= CONV_SPLIT_MIN_PIXELS * pool.threads() => {
                                let (xn, yn) = (SharedPtr(xn), SharedPtr(yn));
                                // SAFETY: the parts take disjoint pixels.
                                pool.run_parts(&|t, parts| conv_pixels(geo, b, bias, xn.get(), col.get(), yn.get(), share(pixels, parts, t)));
                            }
                            _ => conv_pixels(geo, b, bias, xn, col.get(), yn, 0..pixels),
                        }
                    }
                }
                Step::Binary { op, a, b, out, dims, a_st, b_st, o_st } => {
                    let args = (p(*a), p(*b), p(*out), dims.as_slice(), [a_st.as_slice(), b_st.as_slice(), o_st.as_slice()]);
                    // one loop per op, so that each is inlined and vectorised (not a call per element)
                    match op {
                        Bin::Add => binary(args, |x, y| x + y),
                        Bin::Sub => binary(args, |x, y| x - y),
                        Bin::Mul => binary(args, |x, y| x * y),
                        Bin::Div => binary(args, |x, y| x / y),
                        Bin::Max => binary(args, f32::max),
                        Bin::Min => binary(args, f32::min),
                    }
                }
                Step::Unary { f, input, out } => {
                    let y = std::slice::from_raw_parts_mut(p(*out), len(*out));
                    y.copy_from_slice(std::slice::from_raw_parts(p(*input), len(*input)));
                    f.run(y).map_err(|e| format!("{e:#}"))?;
                }
                Step::Copy(c) => {
                    let (src, dst) = (p(c.src).add(c.src_off), p(c.dst).add(c.dst_off));
                    let inner = c.dims.len().saturating_sub(1);
                    let (ss, ds) = (c.src_st.get(inner).copied().unwrap_or(1), c.dst_st.get(inner).copied().unwrap_or(1));
                    for_each_run(&c.dims, [c.src_st.as_slice(), c.dst_st.as_slice()], |[so, d], n| {
                        if ss == 1 && ds == 1 {
                            std::ptr::copy_nonoverlapping(src.add(so), dst.add(d), n);
                        } else if ss == usize::MAX && ds == 1 {
                            // reversed source (stride -1): the run ends at `so`
                            let from = src.add(so.wrapping_sub(n - 1));
                            for i in 0..n {
                                *dst.add(d + i) = *from.add(n - 1 - i);
                            }
                        } else {
                            for i in 0..n {
                                *dst.add(d.wrapping_add(i.wrapping_mul(ds))) = *src.add(so.wrapping_add(i.wrapping_mul(ss)));
                            }
                        }
                    });
                }
                Step::Reduce { input, out, reducer, outer, outer_st, o_st, inner, inner_st } => {
                    let (x, y) = (p(*input), p(*out));
                    let count: usize = inner.iter().product();
                    let mut at = 0;
                    for_each_run(outer, [outer_st.as_slice(), o_st.as_slice()], |[xo, _], n| {
                        let last_st = outer_st.last().copied().unwrap_or(0);
                        for i in 0..n {
                            let mut acc = match reducer {
                                Reducer::Max => f32::NEG_INFINITY,
                                Reducer::Min => f32::INFINITY,
                                _ => 0.0,
                            };
                            for_each_run(inner, [inner_st.as_slice()], |[io], m| {
                                let is = inner_st.last().copied().unwrap_or(0);
                                for j in 0..m {
                                    let v = *x.add(xo + i * last_st + io + j * is);
                                    acc = match reducer {
                                        Reducer::Max => acc.max(v),
                                        Reducer::Min => acc.min(v),
                                        _ => acc + v,
                                    };
                                }
                            });
                            if matches!(reducer, Reducer::Mean) {
                                acc /= count as f32;
                            }
                            *y.add(at) = acc;
                            at += 1;
                        }
                    });
                }
                Step::Lstm { preact, c_prev, h, c, tmp, hidden, rows } => {
                    let hd = *hidden;
                    let pre = std::slice::from_raw_parts_mut(p(*tmp), rows * 4 * hd);
                    pre.copy_from_slice(std::slice::from_raw_parts(p(*preact), rows * 4 * hd));
                    let cp = std::slice::from_raw_parts(p(*c_prev), rows * hd);
                    let hs = std::slice::from_raw_parts_mut(p(*h), rows * hd);
                    let cs = std::slice::from_raw_parts_mut(p(*c), rows * hd);
                    let (sig, tanh) = lstm_funcs();
                    for r in 0..*rows {
                        let row = &mut pre[r * 4 * hd..][..4 * hd];
                        sig.run(&mut row[..3 * hd]).map_err(|e| format!("{e:#}"))?;
                        tanh.run(&mut row[3 * hd..]).map_err(|e| format!("{e:#}"))?;
                        let (cb, hb) = (&mut cs[r * hd..][..hd], &mut hs[r * hd..][..hd]);
                        let cpr = &cp[r * hd..][..hd];
                        for j in 0..hd {
                            cb[j] = row[2 * hd + j] * cpr[j] + row[j] * row[3 * hd + j];
                        }
                        hb.copy_from_slice(cb);
                        tanh.run(hb).map_err(|e| format!("{e:#}"))?;
                        for j in 0..hd {
                            hb[j] *= row[hd + j];
                        }
                    }
                }
                Step::Scan(s) => {
                    let body = &s.body;
                    let bbase = p(s.region);
                    let copy_whole = |from: *const f32, to: *mut f32, n: usize| std::ptr::copy_nonoverlapping(from, to, n);
                    for &(pv, bv) in &s.init {
                        copy_whole(p(pv), body.ptr(bbase, bv), body.values[bv].len());
                    }
                    for i in 0..s.iters {
                        for &(pv, axis, bv) in &s.scan_in {
                            self.slice_copy(p(pv), &self.values[pv].shape, axis, i, body.ptr(bbase, bv), true);
                        }
                        body.run(bbase, padded, pool)?;
                        for &(bv, sv) in &s.state {
                            copy_whole(body.ptr(bbase, bv), body.ptr(bbase, sv), body.values[sv].len());
                        }
                        for &(bv, axis, pv) in &s.scan_out {
                            self.slice_copy(p(pv), &self.values[pv].shape, axis, i, body.ptr(bbase, bv), false);
                        }
                    }
                    for &(bv, pv) in &s.last {
                        copy_whole(body.ptr(bbase, bv), p(pv), len(pv));
                    }
                }
            }
        }
        Ok(())
    }

    /// Copy slice `i` along `axis` of the parent value at `whole` (shape `shape`) to the
    /// contiguous `part` (`to_part`), or back.
    unsafe fn slice_copy(&self, whole: *mut f32, shape: &[usize], axis: usize, i: usize, part: *mut f32, to_part: bool) {
        // No Vec here: this runs per LSTM step.
        let outer: usize = shape[..axis].iter().product();
        let inner: usize = shape[axis + 1..].iter().product();
        let outer_st = shape[axis] * inner;
        for o in 0..outer {
            unsafe {
                let w = whole.add(o * outer_st + i * inner);
                let q = part.add(o * inner);
                if to_part {
                    std::ptr::copy_nonoverlapping(w, q, inner);
                } else {
                    std::ptr::copy_nonoverlapping(q, w, inner);
                }
            }
        }
    }
}

/// tract-linalg's sigmoid and tanh, the kernels tract's own LSTM uses (built once per thread).
fn lstm_funcs() -> (&'static dyn ElementWise<f32>, &'static dyn ElementWise<f32>) {
    use std::sync::OnceLock;
    static F: OnceLock<(Box<dyn ElementWise<f32>>, Box<dyn ElementWise<f32>>)> = OnceLock::new();
    let f = F.get_or_init(|| {
        (
            Func::Sigmoid.ew_f32().unwrap_or_else(|e| panic!("tract-linalg has no f32 sigmoid: {e}")),
            Func::Tanh.ew_f32().unwrap_or_else(|e| panic!("tract-linalg has no f32 tanh: {e}")),
        )
    });
    (f.0.as_ref(), f.1.as_ref())
}

/// One step's share of a run ([`ArenaModel::profile`]).
#[derive(Debug, Clone, PartialEq, serde::Serialize)]
pub struct StepProfile {
    /// What the step is: kernel and shapes (e.g. `gemm 16x1152 . 1152x4608 (f16 panels)`).
    pub step: String,
    /// Mean wall time per run, ms.
    pub ms: f64,
}

fn describe(plan: &Plan, step: &Step) -> String {
    let shape = |v: V| format!("{:?}", plan.values[v].shape);
    match step {
        Step::Gemm { batch, m, b, relu, .. } => format!("gemm {batch}x {m}x{} . {}x{} ({} panels{})", b.k(), b.k(), b.n(), if b.is_half() { "f16" } else { "f32" }, if *relu { ", relu" } else { "" }),
        Step::DirectConv { input, out, kernel } => {
            let name = match kernel.as_ref() {
                ConvKernel::Direct(_) => "direct conv",
                ConvKernel::Winograd(_) => "winograd conv",
            };
            format!("{name} {} -> {}", shape(*input), shape(*out))
        }
        Step::Conv { input, out, .. } => format!("im2col conv {} -> {}", shape(*input), shape(*out)),
        Step::Binary { op, out, .. } => format!("{op:?} -> {}", shape(*out)),
        Step::Unary { f, out, .. } => format!("{} -> {}", f.name(), shape(*out)),
        Step::Copy(c) => format!("copy {}", shape(c.dst)),
        Step::Reduce { reducer, out, .. } => format!("reduce {reducer:?} -> {}", shape(*out)),
        Step::Lstm { rows, hidden, .. } => format!("lstm cell {rows}x{hidden}"),
        Step::Scan(s) => format!("scan x{} ({} steps)", s.iters, s.body.steps.len()),
    }
}

/// Fewest output pixels per thread for which an im2col convolution is split across the pool.
const CONV_SPLIT_MIN_PIXELS: usize = 64;

/// Output pixels `px` of one image of an im2col convolution: their rows of the im2col matrix
/// (`cols`, `pixels x ic·kh·kw`), then their outputs (NCHW `y`), with the bias.
///
/// # Safety
/// `x` holds the image (`ic x h x w`), `cols` the whole im2col matrix, `y` the `oc x pixels`
/// output; parts run at once touch disjoint pixels.
#[allow(clippy::too_many_arguments)]
unsafe fn conv_pixels(geo: &ConvShape, b: &PackedB, bias: &[f32], x: *mut f32, cols: *mut f32, y: *mut f32, px: std::ops::Range<usize>) {
    let [h, w] = geo.input_hw;
    let [ho, wo] = geo.output_hw;
    let [kh, kw] = geo.kernel;
    let kk = geo.ic * kh * kw;
    if px.is_empty() {
        return;
    }
    // SAFETY: the caller's contract; every index below is inside the image or the pixel's row.
    unsafe {
        for pix in px.clone() {
            let (oy, ox) = (pix / wo, pix % wo);
            let row = cols.add(pix * kk);
            let mut at = 0;
            let ix0 = (ox * geo.stride[1]).wrapping_sub(geo.pad[1]);
            let inside_x = ox * geo.stride[1] >= geo.pad[1] && ix0 + kw <= w;
            for c in 0..geo.ic {
                for i in 0..kh {
                    let iy = (oy * geo.stride[0] + i).wrapping_sub(geo.pad[0]);
                    if iy < h && inside_x {
                        // the kernel row lies inside the image: kw contiguous values
                        std::ptr::copy_nonoverlapping(x.add((c * h + iy) * w + ix0), row.add(at), kw);
                        at += kw;
                        continue;
                    }
                    for j in 0..kw {
                        let ix = (ox * geo.stride[1] + j).wrapping_sub(geo.pad[1]);
                        *row.add(at) = if iy < h && ix < w { *x.add((c * h + iy) * w + ix) } else { 0.0 };
                        at += 1;
                    }
                }
            }
        }
        b.run(px.len(), cols.add(px.start * kk), Strides { row: kk, col: 1 }, y.add(px.start), Strides { row: 1, col: ho * wo }, Epilogue { bias: Some(bias), relu: false });
    }
}

/// A product on the pool when there is one, else on this thread (the same bits).
///
/// # Safety
/// As [`PackedB::run`].
#[allow(clippy::too_many_arguments)]
unsafe fn gemm(pool: Option<&SplitPool>, b: &PackedB, m: usize, a: *const f32, a_st: Strides, c: *mut f32, c_st: Strides, epi: Epilogue<'_>) {
    // SAFETY: forwarded.
    unsafe {
        match pool {
            Some(pool) => pool.run(b, m, a, a_st, c, c_st, epi),
            None => b.run(m, a, a_st, c, c_st, epi),
        }
    }
}

/// One graph compiled onto an arena.
pub struct ArenaModel {
    path: PathBuf,
    plan: Plan,
    arena: Vec<f32>,
    /// Offset of the 64-byte aligned start in `arena`.
    start: usize,
    /// The direct/Winograd kernels' padded-input scratch (sized by the warm-up run).
    padded: Vec<f32>,
    input_names: Vec<String>,
    input_shapes: Vec<Vec<usize>>,
    output_names: Vec<String>,
    direct_convs: usize,
    /// Helper threads for the large products ([`ArenaModel::set_threads`]); none: one thread.
    pool: Option<SplitPool>,
}

impl ArenaModel {
    /// Load `path` as [`super::tract::TractModel::load`] does (same input/output checks), then
    /// compile it onto an arena and run it once (warm-up). An op without an arena kernel is
    /// [`ModelError::Unsupported`].
    pub fn load(path: &Path, inputs: &[(&str, Vec<usize>)], outputs: &[(&str, Vec<usize>)]) -> Result<Self, ModelError> {
        let prepared = prepare(path, inputs, outputs, &TractOptions::default())?;
        let model = prepared.model;
        // Lstm epilogue kernels are built before the first run, not in it.
        let _ = lstm_funcs();
        let mut b = Builder::new(path);
        b.compile(&model, &[])?;
        let ins: Vec<V> = model.input_outlets().map_err(|e| super::tract::load_err(path, e))?.iter().map(|o| b.outlets[o]).collect();
        let outs: Vec<V> = model.output_outlets().map_err(|e| super::tract::load_err(path, e))?.iter().map(|o| b.outlets[o]).collect();
        // Outputs that are constants or inputs would not be written by a step: copy them.
        let mut outs2 = Vec::new();
        for v in outs {
            if matches!(b.values[v].loc, Loc::Const(_)) || ins.contains(&v) {
                let shape = b.values[v].shape.clone();
                outs2.push(b.reshape(v, shape));
            } else {
                outs2.push(v);
            }
        }
        let plan = b.finish(ins, outs2);
        let arena = vec![0f32; plan.arena_len + ALIGN];
        let start = arena.as_ptr().align_offset(64).min(ALIGN);
        let mut m = Self {
            path: path.to_path_buf(),
            plan,
            arena,
            start,
            padded: Vec::new(),
            input_names: prepared.input_names,
            input_shapes: prepared.input_shapes,
            output_names: prepared.output_names,
            direct_convs: prepared.direct_convs,
            pool: None,
        };
        m.warm_up()?;
        tracing::debug!(path = %path.display(), arena_bytes = m.arena_bytes(), steps = m.plan.steps.len(), gemm_kernel = super::gemm::kernel_name(), direct_convs = m.direct_convs, "arena plan");
        Ok(m)
    }

    /// Run once on the current inputs: sizes the kernels' per-thread scratch on the calling
    /// thread, so that later runs on this thread allocate nothing.
    pub fn warm_up(&mut self) -> Result<(), ModelError> {
        self.run_in_place()
    }

    /// Run the large matrix products on `threads` threads (this one and `threads - 1` helpers
    /// started now, [`SplitPool`]); 1 stops the helpers. The outputs are the same bits on any
    /// count; a run still allocates nothing.
    pub fn set_threads(&mut self, threads: usize) -> Result<(), SplitError> {
        self.pool = None;
        if threads > 1 {
            self.pool = Some(SplitPool::new(threads)?);
        } else if threads == 0 {
            return Err(SplitError::Threads { threads });
        }
        Ok(())
    }

    /// Threads the large products run on ([`ArenaModel::set_threads`]).
    pub fn threads(&self) -> usize {
        self.pool.as_ref().map_or(1, SplitPool::threads)
    }

    /// Arena size, bytes.
    pub fn arena_bytes(&self) -> usize {
        self.plan.arena_len * 4
    }

    /// Steps of the plan (top level; an LSTM's body counts as one).
    pub fn steps(&self) -> usize {
        self.plan.steps.len()
    }

    /// Convolutions on the direct/Winograd kernels.
    pub fn direct_convs(&self) -> usize {
        self.direct_convs
    }

    /// Input names, graph order (as tract names them).
    pub fn input_names(&self) -> &[String] {
        &self.input_names
    }

    /// Index of output `name` (graph order, as tract names them).
    pub fn output_index(&self, name: &str) -> Option<usize> {
        self.output_names.iter().position(|n| n == name)
    }

    fn base(&mut self) -> *mut f32 {
        // SAFETY: start <= ALIGN < arena.len().
        unsafe { self.arena.as_mut_ptr().add(self.start) }
    }

    /// Input `ix` (graph order, C order), to fill before [`ArenaModel::run_in_place`].
    pub fn input_mut(&mut self, ix: usize) -> &mut [f32] {
        let v = self.plan.inputs[ix];
        let n = self.plan.values[v].len();
        let base = self.base();
        // SAFETY: an arena value of n f32s.
        unsafe { std::slice::from_raw_parts_mut(self.plan.ptr(base, v), n) }
    }

    /// Output `ix` of the last run (graph order, C order).
    pub fn output(&mut self, ix: usize) -> &[f32] {
        let v = self.plan.outputs[ix];
        let n = self.plan.values[v].len();
        let base = self.base();
        // SAFETY: an arena (or const) value of n f32s.
        unsafe { std::slice::from_raw_parts(self.plan.ptr(base, v), n) }
    }

    /// Run on the inputs as filled.
    pub fn run_in_place(&mut self) -> Result<(), ModelError> {
        let base = self.base();
        // SAFETY: the arena holds arena_len f32s from base; see Plan::run.
        unsafe { self.plan.run(base, &mut self.padded, self.pool.as_ref()) }.map_err(|detail| ModelError::Run { path: self.path.clone(), detail })
    }

    /// Mean wall time of each top-level step over `runs` runs on the current inputs, in plan
    /// order: where the time of a run goes (for benchmarks and tools; it allocates its report).
    pub fn profile(&mut self, runs: usize) -> Result<Vec<StepProfile>, ModelError> {
        let runs = runs.max(1);
        let mut total = vec![0f64; self.plan.steps.len()];
        let base = self.base();
        for _ in 0..runs {
            for (i, step) in self.plan.steps.iter().enumerate() {
                let t = std::time::Instant::now();
                // SAFETY: as run_in_place, one step at a time in plan order.
                unsafe { self.plan.run_step(step, base, &mut self.padded, self.pool.as_ref()) }.map_err(|detail| ModelError::Run { path: self.path.clone(), detail })?;
                total[i] += t.elapsed().as_secs_f64();
            }
        }
        Ok(self.plan.steps.iter().zip(total).map(|(step, t)| StepProfile { step: describe(&self.plan, step), ms: t * 1e3 / runs as f64 }).collect())
    }

    /// Run with one f32 buffer per input (graph order, C order); returns every output (this
    /// allocates the returned vectors: for tests and tools, not for the flight loop).
    pub fn run(&mut self, inputs: &[&[f32]]) -> Result<Vec<Vec<f32>>, ModelError> {
        if inputs.len() != self.plan.inputs.len() {
            return Err(ModelError::Run { path: self.path.clone(), detail: format!("{} inputs given, the graph has {}", inputs.len(), self.plan.inputs.len()) });
        }
        for (ix, data) in inputs.iter().enumerate() {
            let dst = self.input_mut(ix);
            if dst.len() != data.len() {
                let want = self.input_shapes[ix].clone();
                return Err(ModelError::Shape { path: self.path.clone(), role: "input", name: self.input_names[ix].clone(), got: vec![data.len()], want });
            }
            dst.copy_from_slice(data);
        }
        self.run_in_place()?;
        Ok((0..self.plan.outputs.len()).map(|ix| self.output(ix).to_vec()).collect())
    }
}

/// Encoder + avoidance policy on arenas, with the encoder's normalisation from its card: the
/// same checks as [`super::tract::TractBackend::load`].
pub struct ArenaBackend {
    encoder: ArenaModel,
    policy: ArenaModel,
    norm: super::preprocess::Normalisation,
    features_ix: usize,
    q_ix: usize,
}

impl ArenaBackend {
    /// Load and check both models (cards, hashes, graphs); any op without an arena kernel is an
    /// error here.
    pub fn load(encoder: &Path, policy: &Path) -> Result<Self, ModelError> {
        use nav_core::avoid::{AVOID_ACTIONS_N, FEATURES, IMAGE_HEIGHT, IMAGE_WIDTH, WINDOW};
        let norm = super::tract::check_cards(encoder, policy)?;
        let encoder = ArenaModel::load(encoder, &[("image", vec![1, 3, IMAGE_HEIGHT, IMAGE_WIDTH])], &[("features", vec![1, FEATURES])])?;
        let policy = ArenaModel::load(policy, &[("features", vec![1, WINDOW, FEATURES])], &[("q", vec![1, AVOID_ACTIONS_N])])?;
        let features_ix = encoder.output_index("features").unwrap_or(0);
        let q_ix = policy.output_index("q").unwrap_or(0);
        Ok(Self { encoder, policy, norm, features_ix, q_ix })
    }

    /// The encoder and the policy.
    pub fn models_mut(&mut self) -> (&mut ArenaModel, &mut ArenaModel) {
        (&mut self.encoder, &mut self.policy)
    }
}

fn micros(since: std::time::Instant) -> u32 {
    since.elapsed().as_micros().min(u128::from(u32::MAX)) as u32
}

impl super::backend::Backend for ArenaBackend {
    fn encode(&mut self, rgb: &[u8], out: &mut crate::control::window::Features) -> Result<super::backend::EncodeTimes, ModelError> {
        let t0 = std::time::Instant::now();
        super::preprocess::rgb8_to_nchw(rgb, &self.norm, self.encoder.input_mut(0));
        let preprocess_us = micros(t0);
        self.encoder.run_in_place()?;
        out.copy_from_slice(self.encoder.output(self.features_ix));
        Ok(super::backend::EncodeTimes { preprocess_us, encode_us: micros(t0).saturating_sub(preprocess_us) })
    }

    fn policy(&mut self, window: &crate::control::window::WindowTensor, q: &mut crate::control::setpoint::QValues) -> Result<(), ModelError> {
        for (dst, row) in self.policy.input_mut(0).chunks_exact_mut(nav_core::avoid::FEATURES).zip(window.iter()) {
            dst.copy_from_slice(row);
        }
        self.policy.run_in_place()?;
        q.copy_from_slice(self.policy.output(self.q_ix));
        Ok(())
    }

    fn warm_up(&mut self) -> Result<(), ModelError> {
        self.encoder.warm_up()?;
        self.policy.warm_up()
    }
}

/// One graph on the backend the config chose, for callers that run a single model (the
/// planner: `flightd plan`).
pub enum AnyModel {
    /// tract's plan.
    Tract(super::tract::TractModel),
    /// The arena.
    Arena(ArenaModel),
}

impl AnyModel {
    /// Load `path` on `kind` (inputs fixed to their shapes; outputs checked), on one thread.
    pub fn load(kind: crate::config::BackendKind, path: &Path, inputs: &[(&str, Vec<usize>)], outputs: &[(&str, Vec<usize>)]) -> Result<Self, ModelError> {
        Self::load_threads(kind, path, inputs, outputs, 1)
    }

    /// [`AnyModel::load`] on `threads` threads: tract's own pool, or the arena's
    /// [`SplitPool`] for its large products ([`ArenaModel::set_threads`]).
    pub fn load_threads(kind: crate::config::BackendKind, path: &Path, inputs: &[(&str, Vec<usize>)], outputs: &[(&str, Vec<usize>)], threads: usize) -> Result<Self, ModelError> {
        let threads_err = |e: SplitError| ModelError::Load { path: path.to_path_buf(), detail: e.to_string() };
        if !(1..=super::split::MAX_THREADS).contains(&threads) {
            return Err(threads_err(SplitError::Threads { threads }));
        }
        Ok(match kind {
            crate::config::BackendKind::Tract => {
                let options = TractOptions { threads, ..TractOptions::default() };
                AnyModel::Tract(super::tract::TractModel::load_with(path, inputs, outputs, &options)?)
            }
            crate::config::BackendKind::Arena => {
                let mut m = ArenaModel::load(path, inputs, outputs)?;
                m.set_threads(threads).map_err(threads_err)?;
                AnyModel::Arena(m)
            }
        })
    }

    /// Index of output `name`.
    pub fn output_index(&self, name: &str) -> Option<usize> {
        match self {
            AnyModel::Tract(m) => m.output_index(name),
            AnyModel::Arena(m) => m.output_index(name),
        }
    }

    /// Index of input `name` (graph order).
    pub fn input_index(&self, name: &str) -> Option<usize> {
        match self {
            AnyModel::Tract(m) => m.input_names().iter().position(|n| n == name),
            AnyModel::Arena(m) => m.input_names().iter().position(|n| n == name),
        }
    }

    /// Run a graph on `inputs` (one buffer per graph input, graph order) and copy the outputs
    /// `outputs` names by index into their buffers (each its output's size). On the arena this
    /// allocates nothing.
    pub fn run_many(&mut self, inputs: &[&[f32]], outputs: &mut [(usize, &mut [f32])]) -> Result<(), ModelError> {
        match self {
            AnyModel::Tract(m) => {
                let got = m.run(inputs)?;
                for (ix, out) in outputs.iter_mut() {
                    let Some(v) = got.get(*ix) else {
                        return Err(ModelError::Run { path: PathBuf::new(), detail: format!("no output #{ix}") });
                    };
                    if v.len() != out.len() {
                        return Err(ModelError::Shape { path: PathBuf::new(), role: "output", name: format!("#{ix}"), got: vec![v.len()], want: vec![out.len()] });
                    }
                    out.copy_from_slice(v);
                }
            }
            AnyModel::Arena(m) => {
                if inputs.len() != m.plan.inputs.len() {
                    return Err(ModelError::Run { path: m.path.clone(), detail: format!("{} inputs given, the graph has {}", inputs.len(), m.plan.inputs.len()) });
                }
                for (ix, data) in inputs.iter().enumerate() {
                    let dst = m.input_mut(ix);
                    if dst.len() != data.len() {
                        return Err(ModelError::Shape { path: m.path.clone(), role: "input", name: m.input_names[ix].clone(), got: vec![data.len()], want: m.input_shapes[ix].clone() });
                    }
                    dst.copy_from_slice(data);
                }
                m.run_in_place()?;
                for (ix, out) in outputs.iter_mut() {
                    if *ix >= m.plan.outputs.len() {
                        return Err(ModelError::Run { path: m.path.clone(), detail: format!("no output #{ix}") });
                    }
                    let n = m.output(*ix).len();
                    if n != out.len() {
                        return Err(ModelError::Shape { path: m.path.clone(), role: "output", name: format!("#{ix}"), got: vec![n], want: vec![out.len()] });
                    }
                    out.copy_from_slice(m.output(*ix));
                }
            }
        }
        Ok(())
    }

    /// Run a one-input graph on `input` and copy output `output` into `out` (its size). On the
    /// arena this allocates nothing.
    pub fn run_into(&mut self, input: &[f32], output: usize, out: &mut [f32]) -> Result<(), ModelError> {
        let (path, got) = match self {
            AnyModel::Tract(m) => {
                let outs = m.run(&[input])?;
                let got = outs.into_iter().nth(output).unwrap_or_default();
                if got.len() == out.len() {
                    out.copy_from_slice(&got);
                    return Ok(());
                }
                (None, got.len())
            }
            AnyModel::Arena(m) => {
                let dst = m.input_mut(0);
                if dst.len() != input.len() {
                    return Err(ModelError::Shape { path: m.path.clone(), role: "input", name: m.input_names[0].clone(), got: vec![input.len()], want: m.input_shapes[0].clone() });
                }
                dst.copy_from_slice(input);
                m.run_in_place()?;
                let path = m.path.clone();
                let got = m.output(output);
                if got.len() == out.len() {
                    out.copy_from_slice(got);
                    return Ok(());
                }
                (Some(path), got.len())
            }
        };
        Err(ModelError::Shape { path: path.unwrap_or_default(), role: "output", name: format!("#{output}"), got: vec![got], want: vec![out.len()] })
    }
}
