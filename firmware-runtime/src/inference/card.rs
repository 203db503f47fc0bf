//! Model cards (`<name>.card.json`, written by `train export`) and the start-up checks that a
//! card matches what this runtime was built for: tensor names and shapes, the Table 4 action
//! table, the 0.4 s decision interval, the window of 5 and the encoder's normalisation.
//! A mismatch is an error before anything arms.

use std::path::{Path, PathBuf};

use nav_core::avoid::{AVOID_ACTIONS, AVOID_ACTIONS_N, DECISION_INTERVAL_S, FEATURES, IMAGE_HEIGHT, IMAGE_WIDTH, WINDOW};

use super::backend::ModelError;
use super::preprocess::Normalisation;

/// Which network a card describes.
#[derive(Debug, Clone, Copy, PartialEq, Eq, serde::Deserialize, serde::Serialize)]
#[serde(rename_all = "snake_case")]
pub enum ModelKind {
    /// Table 2 encoder: image -> 256 features.
    Encoder,
    /// Table 3 avoidance D3RQN: window of features -> 5 Q-values.
    AvoidPolicy,
    /// Global planner D3RQN: window of maps -> 12 Q-values.
    Planner,
    /// The same planner in its streaming form: newest map + LSTM states of the windows in
    /// flight -> 12 Q-values + the next states.
    PlannerStream,
}

/// One tensor in a card.
#[derive(Debug, Clone, PartialEq, Eq, serde::Deserialize)]
pub struct TensorSpec {
    /// Graph input/output name.
    pub name: String,
    /// Shape, C order.
    pub shape: Vec<usize>,
    /// Element type ("float32").
    pub dtype: String,
}

/// The encoder's input normalisation as written in the card.
#[derive(Debug, Clone, PartialEq, serde::Deserialize)]
pub struct CardNormalisation {
    /// Factor on the u8 value (1/255).
    pub scale: f32,
    /// Per-channel mean after scaling.
    pub mean: Vec<f32>,
    /// Per-channel std after scaling.
    pub std: Vec<f32>,
    /// Tensor layout ("NCHW").
    pub layout: String,
    /// Channel order ("RGB").
    pub channel_order: String,
}

/// One row of a policy's action table (m/s, rad/s FRD).
#[derive(Debug, Clone, Copy, PartialEq, serde::Deserialize)]
pub struct CardAction {
    /// Forward speed, m/s.
    pub forward_mps: f32,
    /// Yaw rate, rad/s, FRD (positive turns right).
    pub yaw_rate_rps: f32,
}

/// A model card. Fields the runtime does not check (`training`, `evaluation`, ...) are kept as JSON.
#[derive(Debug, Clone, serde::Deserialize)]
pub struct ModelCard {
    /// Model name.
    pub name: String,
    /// Network kind.
    pub kind: ModelKind,
    /// Architecture description (free form).
    #[serde(default)]
    pub architecture: serde_json::Value,
    /// Parameter count (free form).
    #[serde(default)]
    pub parameters: serde_json::Value,
    /// Graph inputs.
    pub inputs: Vec<TensorSpec>,
    /// Graph outputs.
    pub outputs: Vec<TensorSpec>,
    /// Encoder input normalisation.
    #[serde(default)]
    pub normalisation: Option<CardNormalisation>,
    /// Policy action table, index order.
    #[serde(default)]
    pub action_table: Option<Vec<CardAction>>,
    /// Seconds between decisions the policy was trained with.
    #[serde(default)]
    pub decision_interval_s: Option<f32>,
    /// Feature vectors per decision.
    #[serde(default)]
    pub window: Option<usize>,
    /// ONNX file facts (`sha256` of the file is checked when present).
    #[serde(default)]
    pub onnx: serde_json::Value,
    /// Training provenance (free form).
    #[serde(default)]
    pub training: serde_json::Value,
    /// Evaluation results (free form).
    #[serde(default)]
    pub evaluation: serde_json::Value,
}

/// `<dir>/<stem>.card.json` for `<dir>/<stem>.onnx`.
pub fn card_path(model: &Path) -> PathBuf {
    model.with_extension("card.json")
}

/// `<dir>/<stem>.ref/` for `<dir>/<stem>.onnx`.
pub fn reference_dir(model: &Path) -> PathBuf {
    model.with_extension("ref")
}

/// Read the card beside `model`.
pub fn load(model: &Path) -> Result<ModelCard, ModelError> {
    if !model.exists() {
        return Err(ModelError::Missing { path: model.to_path_buf() });
    }
    let path = card_path(model);
    let text = std::fs::read_to_string(&path).map_err(|e| ModelError::Card { path: path.clone(), detail: e.to_string() })?;
    serde_json::from_str(&text).map_err(|e| ModelError::Card { path, detail: e.to_string() })
}

/// A card field that does not hold the value the runtime needs.
pub(crate) fn mismatch(path: &Path, field: &str, got: impl std::fmt::Debug, want: impl std::fmt::Debug) -> ModelError {
    ModelError::CardMismatch { path: path.to_path_buf(), field: field.to_string(), got: format!("{got:?}"), want: format!("{want:?}") }
}

/// The card's tensor `name` exists with shape `want` and dtype float32.
pub(crate) fn check_tensor(path: &Path, role: &'static str, specs: &[TensorSpec], name: &str, want: &[usize]) -> Result<(), ModelError> {
    let Some(spec) = specs.iter().find(|s| s.name == name) else {
        return Err(ModelError::Shape { path: path.to_path_buf(), role, name: name.to_string(), got: vec![], want: want.to_vec() });
    };
    if spec.shape != want {
        return Err(ModelError::Shape { path: path.to_path_buf(), role, name: name.to_string(), got: spec.shape.clone(), want: want.to_vec() });
    }
    if spec.dtype != "float32" {
        return Err(mismatch(path, &format!("{role}s[{name}].dtype"), &spec.dtype, "float32"));
    }
    Ok(())
}

fn check_kind(path: &Path, card: &ModelCard, want: ModelKind) -> Result<(), ModelError> {
    if card.kind != want {
        return Err(mismatch(path, "kind", card.kind, want));
    }
    Ok(())
}

fn check_decision_constants(path: &Path, card: &ModelCard, required: bool) -> Result<(), ModelError> {
    match card.decision_interval_s {
        Some(d) if (d - DECISION_INTERVAL_S).abs() <= 1e-6 => {}
        None if !required => {}
        other => return Err(mismatch(path, "decision_interval_s", other, DECISION_INTERVAL_S)),
    }
    match card.window {
        Some(WINDOW) => {}
        None if !required => {}
        other => return Err(mismatch(path, "window", other, WINDOW)),
    }
    Ok(())
}

/// If the card records `onnx.sha256`, check that `model` is that file (a card next to a
/// different model would check the wrong thing).
pub fn check_file_hash(model: &Path, card: &ModelCard) -> Result<(), ModelError> {
    use sha2::Digest;
    let Some(want) = card.onnx.get("sha256").and_then(|v| v.as_str()) else { return Ok(()) };
    let bytes = std::fs::read(model).map_err(|e| ModelError::Load { path: model.to_path_buf(), detail: e.to_string() })?;
    let got: String = sha2::Sha256::digest(&bytes).iter().map(|b| format!("{b:02x}")).collect();
    if !got.eq_ignore_ascii_case(want) {
        return Err(mismatch(&card_path(model), "onnx.sha256", got, want));
    }
    Ok(())
}

/// Check an encoder card and return its normalisation.
pub fn check_encoder(path: &Path, card: &ModelCard) -> Result<Normalisation, ModelError> {
    let path = &card_path(path);
    check_kind(path, card, ModelKind::Encoder)?;
    check_tensor(path, "input", &card.inputs, "image", &[1, 3, IMAGE_HEIGHT, IMAGE_WIDTH])?;
    check_tensor(path, "output", &card.outputs, "features", &[1, FEATURES])?;
    check_decision_constants(path, card, false)?;
    let Some(n) = &card.normalisation else {
        return Err(mismatch(path, "normalisation", "missing", "{scale, mean[3], std[3], layout: NCHW, channel_order: RGB}"));
    };
    if n.layout != "NCHW" {
        return Err(mismatch(path, "normalisation.layout", &n.layout, "NCHW"));
    }
    if n.channel_order != "RGB" {
        return Err(mismatch(path, "normalisation.channel_order", &n.channel_order, "RGB"));
    }
    if !(n.scale.is_finite() && n.scale > 0.0) {
        return Err(mismatch(path, "normalisation.scale", n.scale, "a finite value > 0 (1/255)"));
    }
    let three = |field: &str, v: &[f32], positive: bool| -> Result<[f32; 3], ModelError> {
        let ok = v.len() == 3 && v.iter().all(|x| x.is_finite() && (!positive || *x > 0.0));
        if !ok {
            return Err(mismatch(path, field, v, if positive { "3 finite values > 0" } else { "3 finite values" }));
        }
        Ok([v[0], v[1], v[2]])
    };
    Ok(Normalisation { scale: n.scale, mean: three("normalisation.mean", &n.mean, false)?, std: three("normalisation.std", &n.std, true)? })
}

/// Check an avoidance-policy card: tensors, action table == `nav_core::avoid::AVOID_ACTIONS`,
/// decision interval 0.4 s, window 5.
pub fn check_avoid_policy(path: &Path, card: &ModelCard) -> Result<(), ModelError> {
    let path = &card_path(path);
    check_kind(path, card, ModelKind::AvoidPolicy)?;
    check_tensor(path, "input", &card.inputs, "features", &[1, WINDOW, FEATURES])?;
    check_tensor(path, "output", &card.outputs, "q", &[1, AVOID_ACTIONS_N])?;
    check_decision_constants(path, card, true)?;
    let Some(table) = &card.action_table else {
        return Err(mismatch(path, "action_table", "missing", AVOID_ACTIONS));
    };
    let same = table.len() == AVOID_ACTIONS.len()
        && table.iter().zip(AVOID_ACTIONS.iter()).all(|(a, b)| {
            (a.forward_mps - b.forward_mps).abs() <= 1e-6 && (a.yaw_rate_rps - b.yaw_rate_rps).abs() <= 1e-6
        });
    if !same {
        return Err(mismatch(path, "action_table", table, AVOID_ACTIONS));
    }
    Ok(())
}
