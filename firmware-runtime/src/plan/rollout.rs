//! The greedy rollout of paper 3.2 (Fig. 2, Algorithm 1 at evaluation time), exactly as
//! `train/train/eval_plan.py` runs it: the window starts as 5 copies of the first
//! observation; each step the network's argmax heading is applied with
//! `nav_core::plan::plan_step` (the transition the Gymnasium env uses), and the observation at
//! the new position is pushed, until the goal is reached, a step collides (the env ends the
//! episode there) or the step budget runs out. Pure: the network is behind [`HeadingQ`].

use std::fmt;
use std::path::Path;
use std::time::Instant;

use nav_core::plan::{choose_heading, plan_step, Chooser, PlanRules, GOAL_RADIUS_PX, HEADINGS};
use nav_core::raster::{GridMap, MAP_C, MAP_H, MAP_W};
use nav_core::reward::PlanOutcome;

use super::PlanCmdError;

/// Observations per decision, oldest first (Table 5; the card's `window`).
pub const PLAN_WINDOW: usize = 5;
/// Floats in one observation, 3 x 120 x 160 channel-major.
pub const OBS_LEN: usize = MAP_C * MAP_H * MAP_W;

/// Q-values of the 12 headings for a window of observations.
pub trait HeadingQ {
    /// `window` holds `PLAN_WINDOW * OBS_LEN` floats, oldest observation first (the
    /// `[1, 5, 3, 120, 160]` C-order tensor); returns Q for headings 0..12, index = heading.
    fn q(&mut self, window: &[f32], step: usize) -> Result<[f32; HEADINGS], PlanCmdError>;
    /// The model file (or a name for a test double), for messages.
    fn model(&self) -> &Path;
}

/// The last `PLAN_WINDOW` observations, oldest first, in one pre-allocated buffer.
#[derive(Debug, Clone)]
pub struct PlanWindow {
    data: Vec<f32>,
}

impl PlanWindow {
    /// A window holding `PLAN_WINDOW` copies of `first` (training's `window_fill`).
    pub fn filled(first: &[f32]) -> Self {
        let mut data = vec![0.0; PLAN_WINDOW * OBS_LEN];
        for chunk in data.chunks_exact_mut(OBS_LEN) {
            chunk.copy_from_slice(first);
        }
        PlanWindow { data }
    }

    /// Drops the oldest observation and appends `obs`.
    pub fn push(&mut self, obs: &[f32]) {
        self.data.copy_within(OBS_LEN.., 0);
        self.data[(PLAN_WINDOW - 1) * OBS_LEN..].copy_from_slice(obs);
    }

    /// The `[5, 3, 120, 160]` floats, oldest first.
    pub fn as_slice(&self) -> &[f32] {
        &self.data
    }
}

/// How a rollout ended.
#[derive(Debug, Clone, Copy, PartialEq, Eq, serde::Serialize)]
#[serde(rename_all = "snake_case")]
pub enum Outcome {
    /// The last position is within `GOAL_RADIUS_PX` of the goal.
    Reached,
    /// The chosen heading would cross an occupied cell or leave the map.
    Collided,
    /// The step budget ran out.
    MaxSteps,
}

impl fmt::Display for Outcome {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.write_str(match self {
            Outcome::Reached => "reached the goal",
            Outcome::Collided => "collided with a known obstacle or the map edge",
            Outcome::MaxSteps => "ran out of steps (--max-steps)",
        })
    }
}

/// A rollout's path and timing.
#[derive(Debug, Clone, PartialEq)]
pub struct Rollout {
    /// Positions visited, start first, map px (row, col); consecutive ones are one 7 px step apart.
    pub positions_px: Vec<(f32, f32)>,
    /// Heading of each step that moved (index into `nav_core::plan::heading_delta`).
    pub headings: Vec<usize>,
    /// Network decisions taken, the colliding one included.
    pub steps: usize,
    /// How it ended.
    pub outcome: Outcome,
    /// Wall time inside [`HeadingQ::q`], summed, ms.
    pub inference_ms: f64,
    /// The known-map rules flown (`nav_core::plan::PlanRules`).
    pub rules: PlanRules,
    /// Steps where the known-map mask replaced a colliding choice of the network.
    pub mask_overrides: usize,
    /// Steps where a heading reaching the goal replaced the network's choice.
    pub goal_step_overrides: usize,
    /// Steps where a new position replaced the network's revisiting choice.
    pub no_revisit_overrides: usize,
}

/// Index of the largest Q (the first on ties, like `argmax`); `None` if any is not finite.
pub fn argmax(q: &[f32; HEADINGS]) -> Option<usize> {
    if !q.iter().all(|v| v.is_finite()) {
        return None;
    }
    Some(q.iter().enumerate().fold(0, |best, (i, &v)| if v > q[best] { i } else { best }))
}

fn dist(a: (f32, f32), b: (f32, f32)) -> f32 {
    ((a.0 - b.0).powi(2) + (a.1 - b.1).powi(2)).sqrt()
}

/// Greedy rollout from `start` to `goal` (map px) on `map`, at most `max_steps` decisions.
/// A start already within the goal radius is reached in 0 steps without asking the network.
///
/// `rules`: the known-map rules of `nav_core::plan::choose_heading` (the mask never steps into
/// a known obstacle; the goal step takes a step that reaches the goal; no-revisit leaves a
/// loop). Each override is counted by rule. Without the mask a colliding choice ends the
/// rollout (`Collided`).
pub fn greedy_rollout(map: &GridMap, start: (f32, f32), goal: (f32, f32), max_steps: usize, rules: PlanRules, net: &mut dyn HeadingQ) -> Result<Rollout, PlanCmdError> {
    let mut roll = Rollout {
        positions_px: vec![start],
        headings: Vec::new(),
        steps: 0,
        outcome: Outcome::MaxSteps,
        inference_ms: 0.0,
        rules,
        mask_overrides: 0,
        goal_step_overrides: 0,
        no_revisit_overrides: 0,
    };
    if dist(start, goal) <= GOAL_RADIUS_PX {
        roll.outcome = Outcome::Reached;
        return Ok(roll);
    }
    let mut obs = vec![0.0f32; OBS_LEN];
    map.encode_observation(start, goal, &mut obs);
    let mut window = PlanWindow::filled(&obs);
    let mut pos = start;
    while roll.steps < max_steps {
        let t = Instant::now();
        let q = net.q(window.as_slice(), roll.steps)?;
        roll.inference_ms += t.elapsed().as_secs_f64() * 1e3;
        if !q.iter().all(|v| v.is_finite()) {
            return Err(PlanCmdError::NonFiniteQ { path: net.model().to_path_buf(), step: roll.steps, q: q.to_vec() });
        }
        let Some((k, chooser)) = choose_heading(map, pos, goal, &q, &roll.positions_px, rules) else {
            // every heading runs into a known obstacle: fly the network's own choice into it
            roll.steps += 1;
            roll.outcome = Outcome::Collided;
            return Ok(roll);
        };
        match chooser {
            Chooser::Network => {}
            Chooser::Mask => roll.mask_overrides += 1,
            Chooser::GoalStep => roll.goal_step_overrides += 1,
            Chooser::NoRevisit => roll.no_revisit_overrides += 1,
        }
        let step = plan_step(map, pos, goal, k);
        roll.steps += 1;
        if step.outcome == PlanOutcome::Collided {
            roll.outcome = Outcome::Collided;
            return Ok(roll);
        }
        pos = step.next;
        roll.positions_px.push(pos);
        roll.headings.push(k);
        if step.outcome == PlanOutcome::Reached {
            roll.outcome = Outcome::Reached;
            return Ok(roll);
        }
        map.encode_observation(pos, goal, &mut obs);
        window.push(&obs);
    }
    Ok(roll)
}
