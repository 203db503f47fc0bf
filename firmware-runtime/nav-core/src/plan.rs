//! Global-planning action space (paper, 3.2.3: 12 headings 30 degrees apart, step 7 px) and
//! the two classical planners on the same lattice: A* (the optimal step count, to judge the
//! learned planner's "average steps") and RRT (the paper's Table 6 baseline).

use crate::raster::GridMap;
use crate::reward::{plan_reward, PlanOutcome};

/// Number of headings.
pub const HEADINGS: usize = 12;
/// Step length, px (Table 5).
pub const STEP_PX: f32 = 7.0;
/// A position within this distance of the goal has reached it, px.
pub const GOAL_RADIUS_PX: f32 = 5.0;

/// Displacement (d_row, d_col) in px of heading `k`: heading 0 points north (up, -row), then
/// clockwise in 30-degree steps (3 = east, 6 = south, 9 = west), like NED yaw.
pub fn heading_delta(k: usize) -> (f32, f32) {
    let theta = (k % HEADINGS) as f32 * std::f32::consts::PI / 6.0;
    (-STEP_PX * theta.cos(), STEP_PX * theta.sin())
}

fn dist(a: (f32, f32), b: (f32, f32)) -> f32 {
    ((a.0 - b.0).powi(2) + (a.1 - b.1).powi(2)).sqrt()
}

/// The result of one planning step from `pos` with heading `k`.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct PlanStep {
    /// Position after the step (unchanged on collision), px.
    pub next: (f32, f32),
    /// How the step ended.
    pub outcome: PlanOutcome,
    /// Eq. 7 reward.
    pub reward: f32,
}

/// Applies heading `k` at `pos` on `map` towards `goal`: the one transition function that the
/// Gymnasium env, A*, RRT and the runtime's planner share.
pub fn plan_step(map: &GridMap, pos: (f32, f32), goal: (f32, f32), k: usize) -> PlanStep {
    let (dr, dc) = heading_delta(k);
    let next = (pos.0 + dr, pos.1 + dc);
    let d_curr = dist(pos, goal);
    if !map.segment_free(pos, next) {
        return PlanStep { next: pos, outcome: PlanOutcome::Collided, reward: plan_reward(PlanOutcome::Collided, d_curr, d_curr, STEP_PX) };
    }
    let d_next = dist(next, goal);
    let outcome = if d_next <= GOAL_RADIUS_PX { PlanOutcome::Reached } else { PlanOutcome::Moved };
    PlanStep { next, outcome, reward: plan_reward(outcome, d_curr, d_next, STEP_PX) }
}

/// Steps to the goal when heading `k` is taken first and A* is followed after it, for each of
/// the 12 headings (`None`: that heading collides, leaves the map, or strands the vehicle).
/// The minimum is the A* optimum from `pos`; the differences say how much worse each other
/// heading is, which several headings can share (ties), unlike a single A* action.
pub fn heading_costs(map: &GridMap, pos: (f32, f32), goal: (f32, f32)) -> [Option<u32>; HEADINGS] {
    let mut out = [None; HEADINGS];
    for (k, cost) in out.iter_mut().enumerate() {
        let s = plan_step(map, pos, goal, k);
        *cost = match s.outcome {
            PlanOutcome::Reached => Some(1),
            PlanOutcome::Collided => None,
            PlanOutcome::Moved => astar(map, s.next, goal).ok().map(|p| 1 + p.steps() as u32),
        };
    }
    out
}

/// The heading the planner flies from network scores `q`: the best-scored heading whose 7 px
/// step does not hit a known obstacle or leave the map (the map is known, so a step into it is
/// never worth commanding). Ties go to the lower index, like `argmax`. Returns the heading and
/// whether the mask overrode the network's own argmax; `None` if a score is not finite or every
/// heading collides. `mask = false` gives the network's plain argmax (Table 6's raw policy).
pub fn masked_argmax(map: &GridMap, pos: (f32, f32), goal: (f32, f32), q: &[f32; HEADINGS], mask: bool) -> Option<(usize, bool)> {
    let rules = if mask { PlanRules::MASK } else { PlanRules::NONE };
    choose_heading(map, pos, goal, q, &[], rules).map(|(k, by)| (k, by == Chooser::Mask))
}

/// A step landing within this distance of a position already flown counts as a revisit, px.
/// Lattice positions of a loop coincide to float rounding, so 1 px only catches real repeats.
pub const REVISIT_RADIUS_PX: f32 = 1.0;

/// Rules on the known map that the planner applies on top of the network's scores. The network
/// still ranks the headings; a rule only decides among them with facts the map gives exactly.
/// Why: the raw argmax of the shipped D3RQN collides, circles a goal one step away, and
/// oscillates between two cells on some maps (results/plan/README.md measures each rule).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub struct PlanRules {
    /// Never take a step into a known obstacle or off the map (see [`masked_argmax`]).
    pub mask: bool,
    /// When some free heading's step ends within [`GOAL_RADIUS_PX`] of the goal, take the
    /// best-scored such heading: no other step can be shorter.
    pub goal_step: bool,
    /// Skip free headings whose step lands within [`REVISIT_RADIUS_PX`] of a position already
    /// flown, while a free heading that does not exists: a greedy loop never ends by itself.
    pub no_revisit: bool,
}

impl PlanRules {
    /// Every rule: what `flightd plan` and `eval-plan` fly by default.
    pub const ALL: PlanRules = PlanRules { mask: true, goal_step: true, no_revisit: true };
    /// The mask and the goal step, without no-revisit: paths stay shortest-like (no-revisit
    /// rescues maps by long detours), at a lower success rate.
    pub const MASK_GOAL: PlanRules = PlanRules { mask: true, goal_step: true, no_revisit: false };
    /// The known-obstacle mask alone (the planner up to session 6).
    pub const MASK: PlanRules = PlanRules { mask: true, goal_step: false, no_revisit: false };
    /// The network's raw argmax (Table 6's policy as the paper flies it).
    pub const NONE: PlanRules = PlanRules { mask: false, goal_step: false, no_revisit: false };
    /// The names `flightd plan --rules` and `eval-plan --rules` accept, with their rules.
    pub const NAMED: [(&'static str, PlanRules); 4] =
        [("all", PlanRules::ALL), ("mask-goal", PlanRules::MASK_GOAL), ("mask", PlanRules::MASK), ("none", PlanRules::NONE)];

    /// The rules called `name` (see [`PlanRules::NAMED`]).
    pub fn from_name(name: &str) -> Result<PlanRules, UnknownRules> {
        PlanRules::NAMED.iter().find(|(n, _)| *n == name).map(|&(_, r)| r).ok_or_else(|| UnknownRules(name.to_string()))
    }

    /// This set's name in [`PlanRules::NAMED`], if it has one.
    pub fn name(&self) -> Option<&'static str> {
        PlanRules::NAMED.iter().find(|(_, r)| r == self).map(|&(n, _)| n)
    }
}

/// A rule-set name that [`PlanRules::from_name`] does not know.
#[derive(Debug, Clone, PartialEq, Eq, thiserror::Error)]
#[error("unknown planner rules {0:?}: use all (mask + goal step + no revisit), mask-goal (mask + goal step), mask (known-obstacle mask only) or none (the raw argmax)")]
pub struct UnknownRules(pub String);

/// Which rule chose a heading other than the network's argmax.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub enum Chooser {
    /// The network's own argmax was flown.
    Network,
    /// The argmax steps into a known obstacle; the best-scored free heading was flown.
    Mask,
    /// A heading whose step reaches the goal was flown instead.
    GoalStep,
    /// The argmax revisits a position; the best-scored free, new heading was flown.
    NoRevisit,
}

/// The heading the planner flies under `rules`, and which rule chose it. `visited`: positions
/// already flown, start included (the current one too, px); only `no_revisit` reads it.
/// `None` if a score is not finite, or `mask` is on and every heading collides.
/// Order: goal step, then no-revisit (among free headings), then the mask or the raw argmax.
pub fn choose_heading(map: &GridMap, pos: (f32, f32), goal: (f32, f32), q: &[f32; HEADINGS], visited: &[(f32, f32)], rules: PlanRules) -> Option<(usize, Chooser)> {
    if !q.iter().all(|v| v.is_finite()) {
        return None;
    }
    let raw = (0..HEADINGS).fold(0, |b, k| if q[k] > q[b] { k } else { b });
    let best = |ok: &dyn Fn(usize) -> bool| (0..HEADINGS).filter(|&k| ok(k)).fold(None, |b: Option<usize>, k| match b {
        Some(j) if q[j] >= q[k] => Some(j),
        _ => Some(k),
    });
    let steps: [PlanStep; HEADINGS] = core::array::from_fn(|k| plan_step(map, pos, goal, k));
    let tag = |k: usize, rule: Chooser| (k, if k == raw { Chooser::Network } else { rule });
    if rules.goal_step {
        if let Some(k) = best(&|k| steps[k].outcome == PlanOutcome::Reached) {
            return Some(tag(k, Chooser::GoalStep));
        }
    }
    if rules.no_revisit {
        let new = |k: usize| steps[k].outcome != PlanOutcome::Collided && visited.iter().all(|&v| dist(v, steps[k].next) > REVISIT_RADIUS_PX);
        if let Some(k) = best(&new) {
            let raw_collides = steps[raw].outcome == PlanOutcome::Collided;
            return Some(tag(k, if raw_collides { Chooser::Mask } else { Chooser::NoRevisit }));
        }
    }
    if !rules.mask || steps[raw].outcome != PlanOutcome::Collided {
        return Some((raw, Chooser::Network));
    }
    best(&|k| steps[k].outcome != PlanOutcome::Collided).map(|k| (k, Chooser::Mask))
}

/// A lattice path: the headings taken and the positions visited (start first), px.
#[derive(Debug, Clone, PartialEq, Default)]
pub struct LatticePath {
    /// Heading index of each step.
    pub actions: Vec<usize>,
    /// Positions, start first, goal-reaching position last, px.
    pub positions: Vec<(f32, f32)>,
}

impl LatticePath {
    /// Number of steps.
    pub fn steps(&self) -> usize {
        self.actions.len()
    }
}

/// Why a classical planner found no path.
#[derive(Debug, Clone, Copy, PartialEq, Eq, thiserror::Error)]
pub enum PlanError {
    /// Start is outside the map or on an occupied cell.
    #[error("start position is outside the map or inside a known obstacle")]
    StartBlocked,
    /// Goal is outside the map or on an occupied cell.
    #[error("goal position is outside the map or inside a known obstacle")]
    GoalBlocked,
    /// Search exhausted without reaching the goal.
    #[error("no path to the goal on the 12-heading lattice (goal unreachable or search budget spent)")]
    Unreachable,
}

fn check_ends(map: &GridMap, start: (f32, f32), goal: (f32, f32)) -> Result<(), PlanError> {
    if !map.free_at(start.0, start.1) {
        return Err(PlanError::StartBlocked);
    }
    if !map.free_at(goal.0, goal.1) {
        return Err(PlanError::GoalBlocked);
    }
    Ok(())
}

/// A* over the 12-heading lattice. States that fall in the same 1-px cell are merged (the
/// lattice itself is dense), so the step count is optimal up to that merge. The heuristic
/// `ceil((d - GOAL_RADIUS_PX) / STEP_PX)` never overestimates.
pub fn astar(map: &GridMap, start: (f32, f32), goal: (f32, f32)) -> Result<LatticePath, PlanError> {
    use std::cmp::Reverse;
    use std::collections::BinaryHeap;
    check_ends(map, start, goal)?;
    if dist(start, goal) <= GOAL_RADIUS_PX {
        return Ok(LatticePath { actions: vec![], positions: vec![start] });
    }
    let h = |p: (f32, f32)| ((dist(p, goal) - GOAL_RADIUS_PX) / STEP_PX).ceil().max(0.0) as u32;
    let cell = |p: (f32, f32)| (p.0.floor() as i32, p.1.floor() as i32);
    // nodes: position, parent index, action, g
    let mut nodes: Vec<((f32, f32), usize, usize, u32)> = vec![(start, usize::MAX, 0, 0)];
    let mut seen = std::collections::HashSet::new();
    seen.insert(cell(start));
    let mut open = BinaryHeap::new();
    open.push(Reverse((h(start), 0u32, 0usize)));
    while let Some(Reverse((_, g, i))) = open.pop() {
        let pos = nodes[i].0;
        for k in 0..HEADINGS {
            let s = plan_step(map, pos, goal, k);
            match s.outcome {
                PlanOutcome::Collided => continue,
                PlanOutcome::Reached => {
                    nodes.push((s.next, i, k, g + 1));
                    return Ok(backtrack(&nodes, nodes.len() - 1));
                }
                PlanOutcome::Moved => {
                    if seen.insert(cell(s.next)) {
                        nodes.push((s.next, i, k, g + 1));
                        open.push(Reverse((g + 1 + h(s.next), g + 1, nodes.len() - 1)));
                    }
                }
            }
        }
    }
    Err(PlanError::Unreachable)
}

fn backtrack(nodes: &[((f32, f32), usize, usize, u32)], mut i: usize) -> LatticePath {
    let mut actions = Vec::new();
    let mut positions = Vec::new();
    loop {
        positions.push(nodes[i].0);
        if nodes[i].1 == usize::MAX {
            break;
        }
        actions.push(nodes[i].2);
        i = nodes[i].1;
    }
    actions.reverse();
    positions.reverse();
    LatticePath { actions, positions }
}

/// A small deterministic generator so RRT is reproducible from a seed without a dependency.
#[derive(Debug, Clone)]
pub struct SplitMix64(pub u64);

impl SplitMix64 {
    /// Next 64 random bits.
    pub fn next_u64(&mut self) -> u64 {
        self.0 = self.0.wrapping_add(0x9E37_79B9_7F4A_7C15);
        let mut z = self.0;
        z = (z ^ (z >> 30)).wrapping_mul(0xBF58_476D_1CE4_E5B9);
        z = (z ^ (z >> 27)).wrapping_mul(0x94D0_49BB_1331_11EB);
        z ^ (z >> 31)
    }
    /// Uniform in [0, 1).
    pub fn next_f32(&mut self) -> f32 {
        (self.next_u64() >> 40) as f32 / (1u64 << 24) as f32
    }
}

/// RRT settings.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct RrtConfig {
    /// Samples drawn before giving up.
    pub max_iterations: usize,
    /// Probability of sampling the goal instead of a uniform point.
    pub goal_bias: f32,
    /// Seed of the sampler.
    pub seed: u64,
}

impl Default for RrtConfig {
    fn default() -> Self {
        RrtConfig { max_iterations: 5000, goal_bias: 0.1, seed: 0 }
    }
}

/// RRT on the same action space: the nearest tree node is extended by the one of the 12
/// headings closest to the sampled direction; a new node closer than 1 px to an existing
/// one is dropped. Returns the tree path to the first node inside the goal radius.
pub fn rrt(map: &GridMap, start: (f32, f32), goal: (f32, f32), cfg: &RrtConfig) -> Result<LatticePath, PlanError> {
    use crate::raster::{MAP_H, MAP_W};
    check_ends(map, start, goal)?;
    if dist(start, goal) <= GOAL_RADIUS_PX {
        return Ok(LatticePath { actions: vec![], positions: vec![start] });
    }
    let mut rng = SplitMix64(cfg.seed ^ 0xA5A5_5A5A_1234_5678);
    let mut nodes: Vec<((f32, f32), usize, usize, u32)> = vec![(start, usize::MAX, 0, 0)];
    for _ in 0..cfg.max_iterations {
        let sample = if rng.next_f32() < cfg.goal_bias {
            goal
        } else {
            (rng.next_f32() * MAP_H as f32, rng.next_f32() * MAP_W as f32)
        };
        let (ni, _) = nodes
            .iter()
            .enumerate()
            .map(|(i, n)| (i, dist(n.0, sample)))
            .fold((0, f32::INFINITY), |a, b| if b.1 < a.1 { b } else { a });
        let from = nodes[ni].0;
        let ang = (sample.1 - from.1).atan2(-(sample.0 - from.0));
        let k = ((ang / (std::f32::consts::PI / 6.0)).round() as i32).rem_euclid(HEADINGS as i32) as usize;
        let s = plan_step(map, from, goal, k);
        if s.outcome == PlanOutcome::Collided {
            continue;
        }
        if nodes.iter().any(|n| dist(n.0, s.next) < 1.0) {
            continue;
        }
        let g = nodes[ni].3 + 1;
        nodes.push((s.next, ni, k, g));
        if s.outcome == PlanOutcome::Reached {
            return Ok(backtrack(&nodes, nodes.len() - 1));
        }
    }
    Err(PlanError::Unreachable)
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::raster::{MAP_H, MAP_W};

    #[test]
    fn heading_zero_is_north_and_three_is_east() {
        let (r, c) = heading_delta(0);
        assert!((r + 7.0).abs() < 1e-5 && c.abs() < 1e-5);
        let (r, c) = heading_delta(3);
        assert!(r.abs() < 1e-5 && (c - 7.0).abs() < 1e-5);
    }

    #[test]
    fn astar_on_empty_map_takes_the_straight_line_step_count() {
        let map = GridMap::new();
        let p = astar(&map, (60.0, 10.0), (60.0, 150.0)).unwrap();
        // 140 px at 7 px a step, reached within 5 px: ceil((140 - 5) / 7) = 20
        assert_eq!(p.steps(), 20);
    }

    #[test]
    fn astar_goes_around_a_wall_and_reports_an_enclosed_goal_unreachable() {
        let mut map = GridMap::new();
        map.fill_rect_px(20, 78, 120, 84);
        let p = astar(&map, (100.0, 40.0), (100.0, 120.0)).unwrap();
        assert!(p.steps() > 12);
        for w in p.positions.windows(2) {
            assert!(map.segment_free(w[0], w[1]));
        }
        let mut boxed = GridMap::new();
        boxed.fill_rect_px(40, 60, 44, 100);
        boxed.fill_rect_px(76, 60, 80, 100);
        boxed.fill_rect_px(40, 60, 80, 64);
        boxed.fill_rect_px(40, 96, 80, 100);
        assert_eq!(astar(&boxed, (10.0, 10.0), (60.0, 80.0)), Err(PlanError::Unreachable));
        assert_eq!(astar(&boxed, (42.0, 80.0), (60.0, 80.0)), Err(PlanError::StartBlocked));
    }

    #[test]
    fn rrt_finds_a_collision_free_path_no_shorter_than_astar() {
        let mut map = GridMap::new();
        map.fill_rect_px(20, 78, 120, 84);
        let a = astar(&map, (100.0, 40.0), (100.0, 120.0)).unwrap();
        let r = rrt(&map, (100.0, 40.0), (100.0, 120.0), &RrtConfig::default()).unwrap();
        assert!(r.steps() >= a.steps());
        for w in r.positions.windows(2) {
            assert!(map.segment_free(w[0], w[1]));
        }
    }

    #[test]
    fn masked_argmax_never_picks_a_colliding_heading_and_says_when_it_overrode() {
        let mut map = GridMap::new();
        map.fill_rect_px(20, 78, 120, 84); // a wall 5 px east of the start
        let (pos, goal) = ((100.0, 73.0), (100.0, 120.0));
        let mut q = [0.0f32; HEADINGS];
        q[3] = 5.0; // east: into the wall
        q[2] = 4.0; // north-east by 60 deg: also into the wall
        q[0] = 1.0; // north: free
        assert_eq!(masked_argmax(&map, pos, goal, &q, false), Some((3, false)));
        assert_eq!(masked_argmax(&map, pos, goal, &q, true), Some((0, true)));
        q[0] = 9.0;
        assert_eq!(masked_argmax(&map, pos, goal, &q, true), Some((0, false)));
        q[5] = f32::NAN;
        assert_eq!(masked_argmax(&map, pos, goal, &q, true), None);
        // all headings blocked: nothing to fly
        let mut boxed = GridMap::new();
        boxed.fill_rect_px(0, 0, MAP_H as i32, MAP_W as i32);
        assert_eq!(masked_argmax(&boxed, pos, goal, &[0.0; HEADINGS], true), None);
        // ties: the lower index, as argmax
        assert_eq!(masked_argmax(&GridMap::new(), pos, goal, &[1.0; HEADINGS], true), Some((0, false)));
    }

    #[test]
    fn goal_step_takes_a_heading_that_reaches_the_goal_over_a_higher_scored_one() {
        let map = GridMap::new();
        let (pos, goal) = ((60.0, 80.0), (60.0, 87.0)); // the goal is one step east
        let mut q = [0.0f32; HEADINGS];
        q[9] = 5.0; // west: away from the goal
        q[3] = 1.0; // east: reaches it
        assert_eq!(choose_heading(&map, pos, goal, &q, &[pos], PlanRules::ALL), Some((3, Chooser::GoalStep)));
        assert_eq!(choose_heading(&map, pos, goal, &q, &[pos], PlanRules::MASK), Some((9, Chooser::Network)));
        q[3] = 9.0; // the network already picks it: no override to report
        assert_eq!(choose_heading(&map, pos, goal, &q, &[pos], PlanRules::ALL), Some((3, Chooser::Network)));
        // a reaching step through an obstacle is not taken
        let mut walled = GridMap::new();
        walled.fill_rect_px(50, 83, 70, 85);
        q[3] = 1.0;
        assert_eq!(plan_step(&walled, pos, goal, 3).outcome, PlanOutcome::Collided);
        assert_eq!(choose_heading(&walled, pos, goal, &q, &[pos], PlanRules::ALL).map(|c| c.0 == 3), Some(false));
    }

    #[test]
    fn no_revisit_breaks_a_two_cell_loop_and_falls_back_when_every_free_step_revisits() {
        let map = GridMap::new();
        let (goal, a) = ((10.0, 150.0), (60.0, 80.0));
        let b = plan_step(&map, a, goal, 3).next; // one step east of a
        let mut q = [0.0f32; HEADINGS];
        q[9] = 5.0; // west, back onto a
        q[0] = 2.0; // north: new ground
        let visited = [a, b];
        assert_eq!(choose_heading(&map, b, goal, &q, &visited, PlanRules::ALL), Some((0, Chooser::NoRevisit)));
        assert_eq!(choose_heading(&map, b, goal, &q, &visited, PlanRules::MASK), Some((9, Chooser::Network)));
        // every free heading lands on a flown position: the plain mask decides
        let ring: Vec<(f32, f32)> = (0..HEADINGS).map(|k| plan_step(&map, b, goal, k).next).collect();
        assert_eq!(choose_heading(&map, b, goal, &q, &ring, PlanRules::ALL), Some((9, Chooser::Network)));
        // the raw argmax collides and the chosen heading is new: the mask gets the credit
        let mut walled = GridMap::new();
        walled.fill_rect_px(0, 0, 120, b.1 as i32 - 2);
        assert_eq!(plan_step(&walled, b, goal, 9).outcome, PlanOutcome::Collided);
        assert_eq!(choose_heading(&walled, b, goal, &q, &visited, PlanRules::ALL), Some((0, Chooser::Mask)));
    }

    #[test]
    fn plan_rules_names_round_trip_and_an_unknown_name_lists_the_known_ones() {
        for (name, rules) in PlanRules::NAMED {
            assert_eq!(PlanRules::from_name(name), Ok(rules));
            assert_eq!(rules.name(), Some(name));
        }
        let err = PlanRules::from_name("masked").unwrap_err().to_string();
        assert!(err.contains("\"masked\"") && err.contains("all") && err.contains("none"), "{err}");
    }

    #[test]
    fn choose_heading_without_rules_is_the_raw_argmax_and_refuses_non_finite_scores() {
        let mut map = GridMap::new();
        map.fill_rect_px(20, 78, 120, 84);
        let (pos, goal) = ((100.0, 73.0), (100.0, 120.0));
        let mut q = [0.0f32; HEADINGS];
        q[3] = 5.0;
        q[0] = 1.0;
        assert_eq!(choose_heading(&map, pos, goal, &q, &[pos], PlanRules::NONE), Some((3, Chooser::Network)));
        assert_eq!(choose_heading(&map, pos, goal, &q, &[pos], PlanRules::MASK), Some((0, Chooser::Mask)));
        q[7] = f32::INFINITY;
        assert_eq!(choose_heading(&map, pos, goal, &q, &[pos], PlanRules::ALL), None);
    }

    #[test]
    fn heading_costs_minimum_is_the_astar_optimum_and_blocked_headings_are_none() {
        let mut map = GridMap::new();
        map.fill_rect_px(20, 78, 120, 84);
        let (start, goal) = ((100.0, 73.0), (100.0, 120.0));
        let costs = heading_costs(&map, start, goal);
        let best = costs.iter().flatten().min().copied().unwrap();
        assert_eq!(best as usize, astar(&map, start, goal).unwrap().steps());
        // heading 3 (east) runs into the wall 5 px away
        assert_eq!(costs[3], None);
        // on an empty map, straight at the goal is optimal and turning away costs more
        let free = GridMap::new();
        let c = heading_costs(&free, (60.0, 10.0), (60.0, 150.0));
        assert_eq!(c[3], Some(20));
        assert!(c[9].unwrap() > c[3].unwrap());
    }
}
