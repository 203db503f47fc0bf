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
