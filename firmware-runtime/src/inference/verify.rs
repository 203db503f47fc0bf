//! `flightd verify-model`: run a model's reference inputs through tract (or, with
//! `FLIGHTD_BACKEND=arena`, the arena backend) and compare with the exporter's reference
//! outputs (max abs diff <= [`TOLERANCE`]).

use std::path::{Path, PathBuf};

use super::arena::ArenaModel;
use super::backend::ModelError;
use super::card::{self, ModelKind};
use super::npy;
use super::tract::TractModel;
use crate::config::BackendKind;

/// Largest allowed absolute difference between tract and the exporter's reference outputs.
pub const TOLERANCE: f32 = 1e-4;

/// One compared output.
#[derive(Debug, Clone, PartialEq, serde::Serialize)]
pub struct OutputCheck {
    /// Output name.
    pub name: String,
    /// Elements compared.
    pub elements: usize,
    /// Largest absolute difference.
    pub max_abs_diff: f32,
}

/// Result of a successful verification.
#[derive(Debug, Clone, PartialEq, serde::Serialize)]
pub struct VerifyReport {
    /// The model file.
    pub model: PathBuf,
    /// Its kind (from the card).
    pub kind: ModelKind,
    /// The backend that ran the reference inputs.
    pub backend: BackendKind,
    /// Every compared output, all within [`TOLERANCE`].
    pub outputs: Vec<OutputCheck>,
}

/// Verify `model` (a `.onnx` with `<name>.card.json` and `<name>.ref/` beside it) on tract, or
/// on the backend `$FLIGHTD_BACKEND` names when it is set (`arena` | `tract`; another value is
/// an error). The card is also checked against the runtime (encoder and avoidance policy).
pub fn verify_model(model: &Path) -> Result<VerifyReport, ModelError> {
    let backend = match std::env::var_os("FLIGHTD_BACKEND") {
        None => BackendKind::Tract,
        Some(_) => BackendKind::effective(BackendKind::Tract).map_err(|e| ModelError::Run { path: model.to_path_buf(), detail: e.to_string() })?,
    };
    verify_model_on(model, backend)
}

/// The graph inputs in `names` order, from the reference arrays.
fn ordered<'a>(names: &[String], inputs: &'a [(&str, npy::NpyArray)], ref_dir: &Path) -> Result<Vec<&'a [f32]>, ModelError> {
    names
        .iter()
        .map(|name| match inputs.iter().find(|(n, _)| n == name) {
            Some((_, array)) => Ok(array.data.as_slice()),
            None => Err(ModelError::Reference { path: ref_dir.to_path_buf(), detail: format!("no reference for graph input `{name}`") }),
        })
        .collect()
}

/// [`verify_model`] on `backend`.
pub fn verify_model_on(model: &Path, backend: BackendKind) -> Result<VerifyReport, ModelError> {
    let card = card::load(model)?;
    match card.kind {
        ModelKind::Encoder => {
            card::check_encoder(model, &card)?;
        }
        ModelKind::AvoidPolicy => card::check_avoid_policy(model, &card)?,
        ModelKind::Planner | ModelKind::PlannerStream => {}
    }
    card::check_file_hash(model, &card)?;
    let ref_dir = card::reference_dir(model);
    if !ref_dir.is_dir() {
        return Err(ModelError::Reference { path: ref_dir, detail: "reference folder missing".into() });
    }
    let mut inputs = Vec::new();
    for spec in &card.inputs {
        let array = npy::read(&ref_dir.join(format!("input_{}.npy", spec.name)))?;
        if array.shape != spec.shape {
            return Err(ModelError::Shape { path: ref_dir.clone(), role: "input", name: spec.name.clone(), got: array.shape, want: spec.shape.clone() });
        }
        inputs.push((spec.name.as_str(), array));
    }
    let input_shapes: Vec<(&str, Vec<usize>)> = inputs.iter().map(|(n, a)| (*n, a.shape.clone())).collect();
    let output_shapes: Vec<(&str, Vec<usize>)> = card.outputs.iter().map(|s| (s.name.as_str(), s.shape.clone())).collect();
    let (outputs, index): (Vec<Vec<f32>>, Vec<Option<usize>>) = match backend {
        BackendKind::Tract => {
            let mut m = TractModel::load(model, &input_shapes, &output_shapes)?;
            let outputs = m.run(&ordered(m.input_names(), &inputs, &ref_dir)?)?;
            (outputs, card.outputs.iter().map(|s| m.output_index(&s.name)).collect())
        }
        BackendKind::Arena => {
            let mut m = ArenaModel::load(model, &input_shapes, &output_shapes)?;
            let names = m.input_names().to_vec();
            let outputs = m.run(&ordered(&names, &inputs, &ref_dir)?)?;
            (outputs, card.outputs.iter().map(|s| m.output_index(&s.name)).collect())
        }
    };
    let mut checks = Vec::new();
    for (spec, ix) in card.outputs.iter().zip(index) {
        let file = ref_dir.join(format!("output_{}.npy", spec.name));
        if !file.exists() {
            continue;
        }
        let want = npy::read(&file)?;
        let Some(ix) = ix else { continue };
        let got = &outputs[ix];
        if got.len() != want.data.len() {
            return Err(ModelError::Shape { path: model.to_path_buf(), role: "output", name: spec.name.clone(), got: vec![got.len()], want: want.shape });
        }
        let max_abs_diff = got.iter().zip(&want.data).map(|(a, b)| (a - b).abs()).fold(0.0f32, |m, d| if d.is_nan() { f32::INFINITY } else { m.max(d) });
        if max_abs_diff > TOLERANCE {
            return Err(ModelError::Mismatch { path: model.to_path_buf(), output: spec.name.clone(), max_abs_diff, tolerance: TOLERANCE });
        }
        checks.push(OutputCheck { name: spec.name.clone(), elements: got.len(), max_abs_diff });
    }
    if checks.is_empty() {
        return Err(ModelError::Reference { path: ref_dir, detail: "no output_<name>.npy for any card output".into() });
    }
    Ok(VerifyReport { model: model.to_path_buf(), kind: card.kind, backend, outputs: checks })
}
