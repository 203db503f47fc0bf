//! The planner D3RQN (Table 1) on the configured inference backend (the arena by default, or
//! tract; `FLIGHTD_BACKEND`), behind [`HeadingQ`], and the card checks that it is the network
//! this runtime drives, in either of its two exported forms:
//!
//! - the window graph (`planner.onnx`, kind `planner`): input `maps` [1, 5, 3, 120, 160], output
//!   `q` [1, 12]; each decision re-runs the 5-map window from the zero LSTM state;
//! - the streaming graph (`planner_stream.onnx`, kind `planner_stream`, the default): inputs `obs`
//!   [1, 3, 120, 160] and the LSTM states `h`, `c` [4, 4, 1152] of the windows in flight, outputs
//!   `q` [1, 12], `h_out`, `c_out`; each decision feeds the newest map once and carries the state
//!   to the next (the same Q, `train/train/plan_stream.py`).
//!
//! Both need window 5 and a heading table equal to `nav_core::plan::heading_delta` (a model
//! trained with other headings would be steered by the wrong actions).

use std::path::{Path, PathBuf};

use nav_core::plan::{heading_delta, HEADINGS, STEP_PX};
use nav_core::raster::{MAP_C, MAP_H, MAP_W};

use super::rollout::{HeadingQ, OBS_LEN, PLAN_WINDOW};
use super::PlanCmdError;
use crate::inference::backend::ModelError;
use crate::inference::card::{self, check_tensor, mismatch, ModelCard, ModelKind};
use crate::config::{BackendKind, Config};
use crate::inference::arena::AnyModel;

/// Shape of the planner input `maps`: batch, window (oldest first), channels, rows, columns.
pub const MAPS_SHAPE: [usize; 5] = [1, PLAN_WINDOW, MAP_C, MAP_H, MAP_W];
/// Shape of the planner output `q`.
pub const Q_SHAPE: [usize; 2] = [1, HEADINGS];
/// Shape of the streaming planner's newest map `obs`: batch, channels, rows, columns.
pub const OBS_SHAPE: [usize; 4] = [1, MAP_C, MAP_H, MAP_W];
/// Windows whose LSTM state crosses from one decision to the next (the fifth starts from zero).
pub const IN_FLIGHT: usize = PLAN_WINDOW - 1;
/// Mirror views scored per decision (the map, up-down, left-right, both).
pub const VIEWS: usize = 4;
/// LSTM width of the Table 1 planner (the flattened 24 x 6 x 8 convolution output).
pub const LSTM_WIDTH: usize = 1152;
/// Shape of the streaming planner's states `h`, `c` (and `h_out`, `c_out`): windows in flight
/// (row 0 has consumed 4 maps), views, LSTM width.
pub const STATE_SHAPE: [usize; 3] = [IN_FLIGHT, VIEWS, LSTM_WIDTH];
/// Floats in one state tensor.
pub const STATE_LEN: usize = IN_FLIGHT * VIEWS * LSTM_WIDTH;
/// Largest accepted difference between a card heading's displacement and nav_core's, px (the
/// exporter rounds to 6 decimals).
pub const HEADING_TOLERANCE_PX: f32 = 1e-4;

/// One row of the card's `headings` table.
#[derive(Debug, Clone, Copy, PartialEq, serde::Deserialize, serde::Serialize)]
pub struct CardHeading {
    /// Heading index = action index.
    pub index: usize,
    /// Heading, degrees clockwise from north.
    pub heading_deg: f32,
    /// Step length, px.
    pub step_px: f32,
    /// Row displacement of one step, px (negative = north).
    pub d_row_px: f32,
    /// Column displacement of one step, px (positive = east).
    pub d_col_px: f32,
}

#[derive(Debug, serde::Deserialize)]
struct PlannerFields {
    #[serde(default)]
    headings: Option<Vec<CardHeading>>,
}


/// nav_core's heading table in the card's form.
pub fn expected_headings() -> Vec<CardHeading> {
    (0..HEADINGS)
        .map(|k| {
            let (d_row_px, d_col_px) = heading_delta(k);
            CardHeading { index: k, heading_deg: 30.0 * k as f32, step_px: STEP_PX, d_row_px, d_col_px }
        })
        .collect()
}

/// Checks a planner card (`card_file` is the `.card.json`, named in every error): kind
/// (`planner` or `planner_stream`), the kind's tensors, window, heading table (`headings`,
/// required).
pub fn check_planner_card(card_file: &Path, card: &ModelCard, headings: Option<&[CardHeading]>) -> Result<(), ModelError> {
    match card.kind {
        ModelKind::Planner => {
            check_tensor(card_file, "input", &card.inputs, "maps", &MAPS_SHAPE)?;
        }
        ModelKind::PlannerStream => {
            check_tensor(card_file, "input", &card.inputs, "obs", &OBS_SHAPE)?;
            for name in ["h", "c"] {
                check_tensor(card_file, "input", &card.inputs, name, &STATE_SHAPE)?;
            }
            for name in ["h_out", "c_out"] {
                check_tensor(card_file, "output", &card.outputs, name, &STATE_SHAPE)?;
            }
        }
        other => return Err(mismatch(card_file, "kind", other, "planner or planner_stream")),
    }
    check_tensor(card_file, "output", &card.outputs, "q", &Q_SHAPE)?;
    if card.window != Some(PLAN_WINDOW) {
        return Err(mismatch(card_file, "window", card.window, PLAN_WINDOW));
    }
    let want = expected_headings();
    let Some(got) = headings else {
        return Err(mismatch(card_file, "headings", "missing", &want));
    };
    let same = got.len() == want.len()
        && got.iter().zip(&want).all(|(g, w)| {
            g.index == w.index
                && (g.step_px - w.step_px).abs() <= HEADING_TOLERANCE_PX
                && (g.d_row_px - w.d_row_px).abs() <= HEADING_TOLERANCE_PX
                && (g.d_col_px - w.d_col_px).abs() <= HEADING_TOLERANCE_PX
        });
    if !same {
        return Err(mismatch(card_file, "headings", got, &want));
    }
    Ok(())
}

/// Reads the card beside `model` with its planner-only fields.
pub fn load_planner_card(model: &Path) -> Result<(ModelCard, Option<Vec<CardHeading>>), ModelError> {
    let card = card::load(model)?;
    let path = card::card_path(model);
    let text = std::fs::read_to_string(&path).map_err(|e| ModelError::Card { path: path.clone(), detail: e.to_string() })?;
    let extra: PlannerFields = serde_json::from_str(&text).map_err(|e| ModelError::Card { path: path.clone(), detail: format!("headings: {e}") })?;
    Ok((card, extra.headings))
}

/// How the loaded graph is driven.
enum Form {
    /// `planner.onnx`: the whole window per decision.
    Window { q_ix: usize },
    /// `planner_stream.onnx`: the newest map per decision, the state carried in `h`, `c`.
    Stream(Box<StreamState>),
}

/// The streaming graph's tensor indices and the state between decisions (allocated at load).
struct StreamState {
    /// Graph input indices of `obs`, `h`, `c`.
    inputs: [usize; 3],
    /// Graph output indices of `q`, `h_out`, `c_out`.
    outputs: [usize; 3],
    /// LSTM hidden states of the windows in flight, [`STATE_SHAPE`].
    h: Vec<f32>,
    /// LSTM cell states of the windows in flight, [`STATE_SHAPE`].
    c: Vec<f32>,
    /// `h_out`, `c_out` of the last run, copied into `h`, `c` after it.
    h_next: Vec<f32>,
    /// See `h_next`.
    c_next: Vec<f32>,
    /// The `step` the next call must have to continue this rollout.
    next_step: usize,
}

/// The planner network on the backend `FLIGHTD_BACKEND` (or the config default, the arena)
/// names, in the form its card gives: the window graph runs each decision's window from the
/// zero LSTM state; the streaming graph feeds the newest map and carries the state (a call
/// with `step` 0 starts a rollout; a later call must continue it, step by step). On the arena a
/// call allocates nothing.
pub struct PlannerNet {
    path: PathBuf,
    model: AnyModel,
    form: Form,
}

impl PlannerNet {
    /// Checks the card (and the file's sha256 when the card records one), then loads the graph
    /// with its inputs fixed to the card kind's shapes and checks its outputs; one thread.
    pub fn load(path: &Path) -> Result<Self, PlanCmdError> {
        Self::load_threads(path, 1)
    }

    /// [`PlannerNet::load`] with its products on `threads` threads (1 to 16; the same Q bits on
    /// the arena for any count, [`crate::inference::split`]).
    pub fn load_threads(path: &Path, threads: usize) -> Result<Self, PlanCmdError> {
        if !path.is_file() {
            return Err(PlanCmdError::ModelMissing { path: path.to_path_buf() });
        }
        let (card, headings) = load_planner_card(path)?;
        check_planner_card(&card::card_path(path), &card, headings.as_deref())?;
        card::check_file_hash(path, &card)?;
        let kind = BackendKind::effective(Config::default().models.backend)
            .map_err(|e| ModelError::Load { path: path.to_path_buf(), detail: e.to_string() })?;
        let missing = |what: &str, name: &str| ModelError::Load { path: path.to_path_buf(), detail: format!("the graph has no {what} `{name}` (the card lists it): re-export with `python -m train export`") };
        let (model, form) = if card.kind == ModelKind::PlannerStream {
            let model = AnyModel::load_threads(
                kind,
                path,
                &[("obs", OBS_SHAPE.to_vec()), ("h", STATE_SHAPE.to_vec()), ("c", STATE_SHAPE.to_vec())],
                &[("q", Q_SHAPE.to_vec()), ("h_out", STATE_SHAPE.to_vec()), ("c_out", STATE_SHAPE.to_vec())],
                threads,
            )?;
            let mut inputs = [0; 3];
            for (slot, name) in inputs.iter_mut().zip(["obs", "h", "c"]) {
                *slot = model.input_index(name).ok_or_else(|| missing("input", name))?;
            }
            let mut outputs = [0; 3];
            for (slot, name) in outputs.iter_mut().zip(["q", "h_out", "c_out"]) {
                *slot = model.output_index(name).ok_or_else(|| missing("output", name))?;
            }
            let state = StreamState { inputs, outputs, h: vec![0.0; STATE_LEN], c: vec![0.0; STATE_LEN], h_next: vec![0.0; STATE_LEN], c_next: vec![0.0; STATE_LEN], next_step: 0 };
            (model, Form::Stream(Box::new(state)))
        } else {
            let model = AnyModel::load_threads(kind, path, &[("maps", MAPS_SHAPE.to_vec())], &[("q", Q_SHAPE.to_vec())], threads)?;
            let q_ix = model.output_index("q").unwrap_or(0);
            (model, Form::Window { q_ix })
        };
        Ok(PlannerNet { path: path.to_path_buf(), model, form })
    }

    /// Whether this is the streaming graph (`planner_stream`).
    pub fn is_stream(&self) -> bool {
        matches!(self.form, Form::Stream(_))
    }
}

/// One streaming decision on `obs`: runs the graph from `st.h`, `st.c` and moves `h_out`,
/// `c_out` into them.
fn stream_once(model: &mut AnyModel, st: &mut StreamState, obs: &[f32], q: &mut [f32; HEADINGS]) -> Result<(), ModelError> {
    let mut ins: [&[f32]; 3] = [&[], &[], &[]];
    ins[st.inputs[0]] = obs;
    ins[st.inputs[1]] = &st.h;
    ins[st.inputs[2]] = &st.c;
    let [q_ix, h_ix, c_ix] = st.outputs;
    model.run_many(&ins, &mut [(q_ix, &mut q[..]), (h_ix, &mut st.h_next[..]), (c_ix, &mut st.c_next[..])])?;
    std::mem::swap(&mut st.h, &mut st.h_next);
    std::mem::swap(&mut st.c, &mut st.c_next);
    Ok(())
}

impl HeadingQ for PlannerNet {
    fn q(&mut self, window: &[f32], step: usize) -> Result<[f32; HEADINGS], PlanCmdError> {
        let mut q = [0f32; HEADINGS];
        match &mut self.form {
            Form::Window { q_ix } => self.model.run_into(window, *q_ix, &mut q)?,
            Form::Stream(st) => {
                if window.len() != PLAN_WINDOW * OBS_LEN {
                    return Err(ModelError::Shape { path: self.path.clone(), role: "input", name: "window".into(), got: vec![window.len()], want: MAPS_SHAPE.to_vec() }.into());
                }
                let newest = &window[(PLAN_WINDOW - 1) * OBS_LEN..];
                if step == 0 {
                    // a new rollout: its window is 5 copies of the first map
                    st.h.fill(0.0);
                    st.c.fill(0.0);
                    for _ in 0..PLAN_WINDOW {
                        stream_once(&mut self.model, st, newest, &mut q)?;
                    }
                } else if step == st.next_step {
                    stream_once(&mut self.model, st, newest, &mut q)?;
                } else {
                    return Err(PlanCmdError::StreamOrder { path: self.path.clone(), step, expected: st.next_step });
                }
                st.next_step = step + 1;
            }
        }
        Ok(q)
    }

    fn model(&self) -> &Path {
        &self.path
    }
}
