//! The tract-onnx backend: loads the ONNX graphs, checks their real input/output shapes, and
//! runs them on the inference thread (tract allocates per run; that is why it lives there).

use std::path::{Path, PathBuf};
use std::time::Instant;

use tract_onnx::prelude::*;

use nav_core::avoid::{AVOID_ACTIONS_N, FEATURES, IMAGE_HEIGHT, IMAGE_WIDTH, WINDOW};

use super::backend::{Backend, EncodeTimes, ModelError};
use super::card;
use super::preprocess::{rgb8_to_nchw, Normalisation};
use crate::control::setpoint::QValues;
use crate::control::window::{Features, WindowTensor};

/// One optimised ONNX graph with its tensor names.
pub struct TractModel {
    path: PathBuf,
    state: TypedSimpleState,
    input_names: Vec<String>,
    input_shapes: Vec<Vec<usize>>,
    output_names: Vec<String>,
}

/// Fold `Cast(Const)` into a constant. `train export` stores large weights as float16 behind a
/// Cast to float32; tract's own constant folding skips casts whose output exceeds 4 MiB, which
/// would re-cast the 16 MiB LSTM weights on every policy run (~6x slower on this machine).
fn fold_weight_casts(model: &mut TypedModel) -> TractResult<usize> {
    use tract_onnx::tract_core::ops::cast::Cast;
    let mut folded = 0;
    loop {
        let mut found = None;
        for node in model.nodes() {
            let Some(cast) = node.op_as::<Cast>() else { continue };
            if node.inputs.len() != 1 {
                continue;
            }
            let Some(konst) = model.outlet_fact(node.inputs[0])?.konst.clone() else { continue };
            found = Some((node.id, node.name.clone(), konst.cast_to_dt(cast.to)?.into_owned()));
            break;
        }
        let Some((id, name, value)) = found else { return Ok(folded) };
        let mut patch = TypedModelPatch::default();
        let wire = patch.add_const(format!("{name}.folded"), value)?;
        patch.shunt_outside(model, OutletId::new(id, 0), wire)?;
        patch.apply(model)?;
        folded += 1;
    }
}

fn load_err(path: &Path, e: impl std::fmt::Display) -> ModelError {
    ModelError::Load { path: path.to_path_buf(), detail: format!("{e:#}") }
}

impl TractModel {
    /// Load `path`, fixing each named input to the given shape (f32), and check that every
    /// `(name, shape)` in `outputs` exists with that concrete shape.
    pub fn load(path: &Path, inputs: &[(&str, Vec<usize>)], outputs: &[(&str, Vec<usize>)]) -> Result<Self, ModelError> {
        let mut model = tract_onnx::onnx().model_for_path(path).map_err(|e| load_err(path, e))?;
        let input_names: Vec<String> = model
            .input_outlets()
            .map_err(|e| load_err(path, e))?
            .iter()
            .map(|o| model.node(o.node).name.clone())
            .collect();
        let mut input_shapes = Vec::new();
        for (ix, name) in input_names.iter().enumerate() {
            let Some((_, shape)) = inputs.iter().find(|(n, _)| n == name) else {
                return Err(ModelError::Shape { path: path.to_path_buf(), role: "input", name: name.clone(), got: vec![], want: vec![] });
            };
            model.set_input_fact(ix, f32::fact(shape).into()).map_err(|e| load_err(path, e))?;
            input_shapes.push(shape.clone());
        }
        for (name, shape) in inputs {
            if !input_names.iter().any(|n| n == name) {
                return Err(ModelError::Shape { path: path.to_path_buf(), role: "input", name: name.to_string(), got: vec![], want: shape.clone() });
            }
        }
        let mut typed = model.into_typed().map_err(|e| load_err(path, e))?;
        let folded = fold_weight_casts(&mut typed).map_err(|e| load_err(path, e))?;
        tracing::debug!(path = %path.display(), folded, "weight casts folded");
        let mut output_names = Vec::new();
        for (ix, outlet) in typed.output_outlets().map_err(|e| load_err(path, e))?.iter().enumerate() {
            let name = typed.outlet_label(*outlet).map(str::to_string).unwrap_or_else(|| typed.node(outlet.node).name.clone());
            let fact = typed.output_fact(ix).map_err(|e| load_err(path, e))?;
            if let Some((_, want)) = outputs.iter().find(|(n, _)| *n == name) {
                let got = fact.shape.as_concrete().map(<[usize]>::to_vec).unwrap_or_default();
                if &got != want {
                    return Err(ModelError::Shape { path: path.to_path_buf(), role: "output", name, got, want: want.clone() });
                }
            }
            output_names.push(name);
        }
        for (name, want) in outputs {
            if !output_names.iter().any(|n| n == name) {
                return Err(ModelError::Shape { path: path.to_path_buf(), role: "output", name: name.to_string(), got: vec![], want: want.clone() });
            }
        }
        let plan = typed
            .into_optimized()
            .and_then(|m| m.into_runnable())
            .map_err(|e| load_err(path, e))?;
        let state = plan.spawn().map_err(|e| load_err(path, e))?;
        Ok(Self { path: path.to_path_buf(), state, input_names, input_shapes, output_names })
    }

    /// Graph input names, in graph order.
    pub fn input_names(&self) -> &[String] {
        &self.input_names
    }

    /// Graph output names, in graph order.
    pub fn output_names(&self) -> &[String] {
        &self.output_names
    }

    /// Index of output `name`.
    pub fn output_index(&self, name: &str) -> Option<usize> {
        self.output_names.iter().position(|n| n == name)
    }

    /// Run with one f32 buffer per input (graph order, C order, shapes as loaded); returns
    /// every output as a flat f32 vector.
    pub fn run(&mut self, inputs: &[&[f32]]) -> Result<Vec<Vec<f32>>, ModelError> {
        let run_err = |e: TractError| ModelError::Run { path: self.path.clone(), detail: format!("{e:#}") };
        let mut values: TVec<TValue> = tvec![];
        for (data, shape) in inputs.iter().zip(&self.input_shapes) {
            values.push(Tensor::from_shape(shape, data).map_err(run_err)?.into());
        }
        let outputs = self.state.run(values).map_err(|e| ModelError::Run { path: self.path.clone(), detail: format!("{e:#}") })?;
        outputs
            .iter()
            .map(|v| {
                v.try_as_plain_ram()
                    .and_then(|p| p.as_slice::<f32>().map(<[f32]>::to_vec))
                    .map_err(|e| ModelError::Run { path: self.path.clone(), detail: format!("{e:#}") })
            })
            .collect()
    }
}

/// Encoder + avoidance policy on tract, with the encoder's normalisation from its card.
pub struct TractBackend {
    encoder: TractModel,
    policy: TractModel,
    norm: Normalisation,
    image: Vec<f32>,
    window: Vec<f32>,
    features_ix: usize,
    q_ix: usize,
}

impl TractBackend {
    /// Load and check both models (cards and graphs). Any mismatch is an error here, at
    /// start-up, before the state machine runs.
    pub fn load(encoder: &Path, policy: &Path) -> Result<Self, ModelError> {
        let encoder_card = card::load(encoder)?;
        let norm = card::check_encoder(encoder, &encoder_card)?;
        let policy_card = card::load(policy)?;
        card::check_avoid_policy(policy, &policy_card)?;
        card::check_file_hash(encoder, &encoder_card)?;
        card::check_file_hash(policy, &policy_card)?;
        let encoder = TractModel::load(
            encoder,
            &[("image", vec![1, 3, IMAGE_HEIGHT, IMAGE_WIDTH])],
            &[("features", vec![1, FEATURES])],
        )?;
        let policy = TractModel::load(policy, &[("features", vec![1, WINDOW, FEATURES])], &[("q", vec![1, AVOID_ACTIONS_N])])?;
        let features_ix = encoder.output_index("features").unwrap_or(0);
        let q_ix = policy.output_index("q").unwrap_or(0);
        Ok(Self {
            encoder,
            policy,
            norm,
            image: vec![0.0; 3 * IMAGE_HEIGHT * IMAGE_WIDTH],
            window: vec![0.0; WINDOW * FEATURES],
            features_ix,
            q_ix,
        })
    }
}

fn micros(since: Instant) -> u32 {
    since.elapsed().as_micros().min(u128::from(u32::MAX)) as u32
}

impl Backend for TractBackend {
    fn encode(&mut self, rgb: &[u8], out: &mut Features) -> Result<EncodeTimes, ModelError> {
        let t0 = Instant::now();
        rgb8_to_nchw(rgb, &self.norm, &mut self.image);
        let preprocess_us = micros(t0);
        let t1 = Instant::now();
        let outputs = self.encoder.run(&[&self.image])?;
        let features = outputs.get(self.features_ix).map_or(&[][..], Vec::as_slice);
        if features.len() != FEATURES {
            return Err(ModelError::Shape { path: self.encoder.path.clone(), role: "output", name: "features".into(), got: vec![features.len()], want: vec![1, FEATURES] });
        }
        out.copy_from_slice(features);
        Ok(EncodeTimes { preprocess_us, encode_us: micros(t1) })
    }

    fn policy(&mut self, window: &WindowTensor, q: &mut QValues) -> Result<(), ModelError> {
        for (dst, row) in self.window.chunks_exact_mut(FEATURES).zip(window.iter()) {
            dst.copy_from_slice(row);
        }
        let outputs = self.policy.run(&[&self.window])?;
        let values = outputs.get(self.q_ix).map_or(&[][..], Vec::as_slice);
        if values.len() != AVOID_ACTIONS_N {
            return Err(ModelError::Shape { path: self.policy.path.clone(), role: "output", name: "q".into(), got: vec![values.len()], want: vec![1, AVOID_ACTIONS_N] });
        }
        q.copy_from_slice(values);
        Ok(())
    }
}
