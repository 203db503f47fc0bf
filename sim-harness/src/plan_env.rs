//! The Rust core of `QuadPlan-v0` (paper, 3.2 and Fig. 8): a 120x160 map with 4 random
//! rectangular obstacles of random position and size per episode, random start and goal
//! (always connected, checked with A*), 12 headings of 7 px, reward eq. 7.

use nav_core::plan::{astar, plan_step, PlanError};
use nav_core::raster::{GridMap, MAP_C, MAP_H, MAP_W};
use nav_core::reward::PlanOutcome;
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;

/// Episode settings.
#[derive(Debug, Clone, Copy, PartialEq, serde::Serialize, serde::Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct PlanConfig {
    /// Obstacles per map (Table 5: 4).
    pub obstacles: u32,
    /// Obstacle edge length range, px.
    pub obstacle_size_px: [u32; 2],
    /// Least straight-line distance between start and goal, px.
    pub min_start_goal_px: f32,
    /// Steps after which the episode is truncated.
    pub max_steps: u32,
    /// Unit of eq. 7's distances, px (must be > 0). 1 (the default) reads `d_curr`, `d_next` and
    /// `d_step` in pixels: a step at right angles to the goal then costs `K * 7 = 21`, more than a
    /// collision's -10, so any detour longer than 20 / K = 6.7 px of extra path is worth less than
    /// crashing. The step length (7) reads them in steps: the goal's +10 against the collision's
    /// -10 is then worth a detour of up to 6.7 extra steps. Only the move term is divided; +10 and
    /// -10 stay as they are.
    pub distance_unit_px: f32,
}

impl Default for PlanConfig {
    fn default() -> Self {
        PlanConfig { obstacles: 4, obstacle_size_px: [10, 40], min_start_goal_px: 60.0, max_steps: 100, distance_unit_px: 1.0 }
    }
}

/// What one step produced.
#[derive(Debug, Clone, Copy, PartialEq, serde::Serialize)]
pub struct PlanEnvStep {
    /// Eq. 7 reward.
    pub reward: f32,
    /// Reached the goal or collided.
    pub terminated: bool,
    /// Step budget spent.
    pub truncated: bool,
    /// Reached the goal.
    pub success: bool,
    /// Steps so far.
    pub steps: u32,
}

/// The environment.
pub struct PlanEnv {
    cfg: PlanConfig,
    map: GridMap,
    pos: (f32, f32),
    goal: (f32, f32),
    steps: u32,
    astar_steps: usize,
    obs: Vec<f32>,
    ready: bool,
}

/// Draws one episode's map, start and goal from `seed` (the same seed, the same map).
pub fn random_map(cfg: &PlanConfig, seed: u64) -> (GridMap, (f32, f32), (f32, f32), usize) {
    let mut rng = ChaCha8Rng::seed_from_u64(seed ^ 0x504C_414E);
    let mut map = GridMap::new();
    loop {
        map.clear();
        for _ in 0..cfg.obstacles {
            let h = rng.random_range(cfg.obstacle_size_px[0]..=cfg.obstacle_size_px[1]) as i32;
            let w = rng.random_range(cfg.obstacle_size_px[0]..=cfg.obstacle_size_px[1]) as i32;
            let r0 = rng.random_range(0..(MAP_H as i32 - h).max(1));
            let c0 = rng.random_range(0..(MAP_W as i32 - w).max(1));
            map.fill_rect_px(r0, c0, r0 + h, c0 + w);
        }
        for _ in 0..50 {
            let s = (rng.random_range(3.0..MAP_H as f32 - 3.0), rng.random_range(3.0..MAP_W as f32 - 3.0));
            let g = (rng.random_range(3.0..MAP_H as f32 - 3.0), rng.random_range(3.0..MAP_W as f32 - 3.0));
            if ((s.0 - g.0).powi(2) + (s.1 - g.1).powi(2)).sqrt() < cfg.min_start_goal_px {
                continue;
            }
            match astar(&map, s, g) {
                Ok(p) => return (map, s, g, p.steps()),
                Err(PlanError::StartBlocked | PlanError::GoalBlocked | PlanError::Unreachable) => continue,
            }
        }
    }
}

impl PlanEnv {
    /// A new environment; call `reset` first.
    pub fn new(cfg: PlanConfig) -> Self {
        PlanEnv { cfg, map: GridMap::new(), pos: (0.0, 0.0), goal: (0.0, 0.0), steps: 0, astar_steps: 0, obs: vec![0.0; MAP_C * MAP_H * MAP_W], ready: false }
    }

    /// Starts the episode of `seed`.
    pub fn reset(&mut self, seed: u64) {
        let (map, s, g, a) = random_map(&self.cfg, seed);
        self.load(map, s, g, a);
    }

    /// Starts an episode on a given map (e.g. a scenario's known obstacles).
    pub fn load(&mut self, map: GridMap, start_px: (f32, f32), goal_px: (f32, f32), astar_steps: usize) {
        self.map = map;
        self.pos = start_px;
        self.goal = goal_px;
        self.steps = 0;
        self.astar_steps = astar_steps;
        self.map.encode_observation(self.pos, self.goal, &mut self.obs);
        self.ready = true;
    }

    /// Takes heading `k`. `None` if `k` is not a heading or the episode is over.
    pub fn step(&mut self, k: usize) -> Option<PlanEnvStep> {
        if !self.ready || k >= nav_core::plan::HEADINGS {
            return None;
        }
        let s = plan_step(&self.map, self.pos, self.goal, k);
        self.pos = s.next;
        self.steps += 1;
        let terminated = s.outcome != PlanOutcome::Moved;
        let truncated = !terminated && self.steps >= self.cfg.max_steps;
        self.ready = !(terminated || truncated);
        self.map.encode_observation(self.pos, self.goal, &mut self.obs);
        // the move term is linear in the distances, so reading them in another unit divides it
        let reward = if s.outcome == PlanOutcome::Moved { s.reward / self.cfg.distance_unit_px } else { s.reward };
        Some(PlanEnvStep { reward, terminated, truncated, success: s.outcome == PlanOutcome::Reached, steps: self.steps })
    }

    /// Current observation, 3x120x160 channel-major.
    pub fn observation(&self) -> &[f32] {
        &self.obs
    }
    /// The map.
    pub fn map(&self) -> &GridMap {
        &self.map
    }
    /// Current position, px (row, col).
    pub fn position(&self) -> (f32, f32) {
        self.pos
    }
    /// Goal, px (row, col).
    pub fn goal(&self) -> (f32, f32) {
        self.goal
    }
    /// A* optimum for this episode, steps.
    pub fn astar_steps(&self) -> usize {
        self.astar_steps
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn same_seed_gives_identical_maps_and_astar_path_replays_to_success() {
        let cfg = PlanConfig::default();
        let (a, sa, ga, na) = random_map(&cfg, 11);
        let (b, sb, gb, nb) = random_map(&cfg, 11);
        assert_eq!((a.cells(), sa, ga, na), (b.cells(), sb, gb, nb));
        let mut env = PlanEnv::new(cfg);
        env.reset(11);
        let path = astar(env.map(), env.position(), env.goal()).unwrap();
        let mut last = None;
        for &k in &path.actions {
            last = env.step(k);
        }
        assert!(last.unwrap().success);
        assert_eq!(path.steps(), env.astar_steps());
    }

    #[test]
    fn eq7_in_step_units_divides_the_move_term_only() {
        let px = PlanConfig::default();
        let steps = PlanConfig { distance_unit_px: nav_core::plan::STEP_PX, ..px };
        let (mut a, mut b) = (PlanEnv::new(px), PlanEnv::new(steps));
        for seed in 0..20 {
            a.reset(seed);
            b.reset(seed);
            for k in 0..40 {
                let (ra, rb) = match (a.step(k % 12), b.step(k % 12)) {
                    (Some(ra), Some(rb)) => (ra, rb),
                    (None, None) => break,
                    other => panic!("the two units flew different episodes: {other:?}"),
                };
                assert_eq!((ra.terminated, ra.success), (rb.terminated, rb.success));
                if ra.terminated {
                    assert_eq!(ra.reward, rb.reward, "reaching and colliding keep +10 / -10");
                } else {
                    assert!((ra.reward / nav_core::plan::STEP_PX - rb.reward).abs() < 1e-5);
                    assert!(rb.reward <= 1e-5 && rb.reward >= -2.0 * nav_core::reward::PLAN_K - 1e-4, "a move costs 0 to 2 K steps");
                }
            }
        }
    }
}
