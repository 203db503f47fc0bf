//! The privileged expert flown in the real `QuadAvoid-v0` core: it is what avoidance policies
//! imitate, so if the dynamics, the controller or the lookahead drift apart it stops surviving.

use sim_harness::avoid_env::{AvoidConfig, AvoidEnv};
use sim_harness::avoid_expert::{best_action, ExpertConfig};
use sim_harness::Family;

#[test]
fn the_expert_survives_fifty_decisions_in_nearly_every_flight_of_each_family() {
    let expert = ExpertConfig::default();
    let mut failures = Vec::new();
    for family in Family::ALL {
        let mut env = AvoidEnv::new(AvoidConfig { family: Some(family), ..AvoidConfig::default() });
        for seed in 600_000..600_005u64 {
            env.reset(seed).unwrap();
            loop {
                let sim = env.sim().unwrap();
                let a = best_action(&expert.action_values(sim.scenario(), &sim.state()));
                let s = env.step(a).unwrap();
                if s.terminated {
                    failures.push((family, seed, s.decisions));
                    break;
                }
                if s.truncated {
                    break;
                }
            }
        }
    }
    // 100/100, 99/100, 99/100 on seeds 500,000.. when the defaults were chosen; one miss in 15 is noise.
    assert!(failures.len() <= 1, "expert collided in {failures:?}");
}

#[test]
fn the_visible_scenario_holds_only_obstacles_the_camera_showed_within_the_window() {
    let mut env = AvoidEnv::new(AvoidConfig { family: Some(Family::Dense), ..AvoidConfig::default() });
    env.reset(600_010).unwrap();
    let all = env.sim().unwrap().scenario().obstacles.len();
    let now = env.visible_scenario(1).unwrap().obstacles;
    assert!(!now.is_empty() && now.len() < all, "{} of {all} obstacles visible at the spawn", now.len());
    // Everything seen now lies in the 90 deg view ahead (bearing of its disc within 45 deg + its half-width).
    let st = env.sim().unwrap().state();
    for o in &now {
        let (cx, cy) = o.footprint.centre();
        let (dx, dy) = (cx - st.position_ned_m[0], cy - st.position_ned_m[1]);
        let d = (dx * dx + dy * dy).sqrt();
        let rel = (dy.atan2(dx) - st.euler_rad[2] + std::f32::consts::PI).rem_euclid(std::f32::consts::TAU) - std::f32::consts::PI;
        let half = (o.footprint.bounding_radius() / d).min(1.0).asin();
        assert!(rel.abs() <= std::f32::consts::FRAC_PI_4 + half + 0.02, "obstacle at bearing {rel} rad marked visible");
    }
    // Turning hard right for 6 decisions (1.2 rad): the window of 5 frames forgets what it saw
    // at the spawn unless it is still in view; a window of 100 remembers all of it.
    for _ in 0..6 {
        env.step(3).unwrap();
    }
    let (w1, w5, w100) = (env.visible_scenario(1).unwrap().obstacles, env.visible_scenario(5).unwrap().obstacles, env.visible_scenario(100).unwrap().obstacles);
    assert!(w1.len() <= w5.len() && w5.len() <= w100.len() && w100.len() <= all);
    assert!(now.iter().all(|o| w100.contains(o)), "a window of 100 frames forgot an obstacle seen at the spawn");
    assert!(now.iter().any(|o| !w5.contains(o)), "after a 1.2 rad turn the 5-frame window still holds everything seen at the spawn");
}

#[test]
fn the_visible_or_known_scenario_adds_every_known_obstacle_and_nothing_unseen_and_unknown() {
    let mut env = AvoidEnv::new(AvoidConfig { family: Some(Family::Urban), ..AvoidConfig::default() });
    env.reset(600_011).unwrap();
    let all = env.sim().unwrap().scenario().obstacles.clone();
    let seen = env.visible_scenario(1).unwrap().obstacles;
    let both = env.visible_or_known_scenario(1).unwrap().obstacles;
    let known: Vec<_> = all.iter().filter(|o| o.known).collect();
    assert!(known.len() >= 4, "the four boundary walls at least are known");
    assert!(known.iter().all(|o| both.contains(o)) && seen.iter().all(|o| both.contains(o)));
    assert!(both.iter().all(|o| o.known || seen.contains(o)), "an unseen unknown obstacle was added");
    assert!(both.len() < all.len(), "urban has unknown obstacles out of view at the spawn");
}

#[test]
fn min_obstacle_m_is_the_closest_approach_within_the_step_and_reaches_contact_on_a_collision() {
    // Flying straight through a dense scenario ends in a collision; every step's closest approach
    // is at most its end-of-step distance, and the colliding step's reaches the vehicle's ball.
    let mut env = AvoidEnv::new(AvoidConfig { family: Some(Family::Dense), ..AvoidConfig::default() });
    let radius = env.config().sim.vehicle.collision_radius_m;
    for seed in 600_020..600_040u64 {
        env.reset(seed).unwrap();
        loop {
            let s = env.step(0).unwrap();
            assert!(s.min_obstacle_m <= s.nearest_obstacle_m, "seed {seed}: {} > {}", s.min_obstacle_m, s.nearest_obstacle_m);
            if s.terminated {
                assert!(s.min_obstacle_m <= radius + 0.05, "seed {seed}: collided {} m from the nearest surface", s.min_obstacle_m);
                return;
            }
            if s.truncated {
                break;
            }
        }
    }
    panic!("flying straight survived twenty dense scenarios: the test needs another family or seeds");
}

#[test]
fn blind_steps_fly_the_same_physics_as_rendered_steps() {
    let mut seen = AvoidEnv::new(AvoidConfig { family: Some(Family::Urban), ..AvoidConfig::default() });
    let mut blind = AvoidEnv::new(AvoidConfig { family: Some(Family::Urban), ..AvoidConfig::default() });
    seen.reset(600_123).unwrap();
    blind.reset(600_123).unwrap();
    for k in 0..30usize {
        let a = [0, 1, 3, 0, 2, 4][k % 6];
        let s = seen.step(a).unwrap();
        let b = blind.step_blind(a).unwrap();
        assert_eq!((s.terminated, s.truncated, s.decisions), (b.terminated, b.truncated, b.decisions), "step {k}");
        assert_eq!(seen.sim().unwrap().state(), blind.sim().unwrap().state(), "state after step {k}");
        if s.terminated {
            break;
        }
    }
}

#[test]
fn the_expert_rollout_ends_where_the_expert_flying_step_by_step_ends() {
    let expert = ExpertConfig::default();
    let mut env = AvoidEnv::new(AvoidConfig { family: Some(Family::Dense), ..AvoidConfig::default() });
    for seed in [600_007u64, 600_011] {
        // A few decisions of a bad pilot (always the hardest left turn), then the expert.
        env.reset(seed).unwrap();
        for _ in 0..4 {
            env.step(4).unwrap();
        }
        let roll = env.expert_rollout(&expert).unwrap();
        env.reset(seed).unwrap();
        for _ in 0..4 {
            env.step(4).unwrap();
        }
        let last = loop {
            let sim = env.sim().unwrap();
            let s = env.step(best_action(&expert.action_values(sim.scenario(), &sim.state()))).unwrap();
            if s.terminated || s.truncated {
                break s;
            }
        };
        assert_eq!((roll.terminated, roll.truncated, roll.decisions), (last.terminated, last.truncated, last.decisions), "seed {seed}");
        assert!(matches!(env.expert_rollout(&expert), Err(sim_harness::avoid_env::EnvError::Finished)), "a finished episode is an error, not a silent no-op");
    }
}
