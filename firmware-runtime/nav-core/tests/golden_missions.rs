//! The mission benchmark cannot drift: every figure of `results/mission/` flew the missions
//! `nav_core::mission::generate(family_of_seed(seed), seed)` makes (the benchmark world of the
//! seed plus a drawn goal). This pins a digest of the first 30 held-out missions (5,000,000 ..)
//! and the first 30 validation missions (4,000,000 ..): sha256 of the mission's compact
//! serde_json world (goal included) and its generator facts, first 16 hex digits.
//!
//! If this fails, a mission moved: do not update the table; find what changed it. A new
//! benchmark is new seeds, not an edit of these.

use nav_core::mission::{family_of_seed, generate, MISSION_HELD_OUT_SEED_START, MISSION_VALIDATION_SEED_START};
use sha2::{Digest, Sha256};

fn digest(seed: u64) -> String {
    match generate(family_of_seed(seed), seed) {
        None => "none".into(),
        Some(m) => {
            let json = serde_json::to_string(&m.scenario).expect("a scenario serialises");
            let text = format!("{json}|{}|{}", m.unknown_on_path, m.astar_known_steps);
            Sha256::digest(text.as_bytes()).iter().take(8).map(|b| format!("{b:02x}")).collect()
        }
    }
}

fn seeds() -> impl Iterator<Item = u64> {
    (MISSION_HELD_OUT_SEED_START..MISSION_HELD_OUT_SEED_START + 30).chain(MISSION_VALIDATION_SEED_START..MISSION_VALIDATION_SEED_START + 30)
}

#[test]
fn held_out_and_validation_missions_match_their_recorded_digests() {
    let got: Vec<(u64, String)> = seeds().map(|s| (s, digest(s))).collect();
    let moved: Vec<String> = got
        .iter()
        .filter(|(s, d)| GOLDEN.iter().find(|g| g.0 == *s).map(|g| g.1) != Some(d.as_str()))
        .map(|(s, d)| format!("    ({s}, \"{d}\"),"))
        .collect();
    assert_eq!(GOLDEN.len(), 60, "the table pins 60 missions");
    assert!(moved.is_empty(), "{} of {} missions moved (now):\n{}", moved.len(), GOLDEN.len(), moved.join("\n"));
}

#[test]
fn every_pinned_seed_has_a_mission_in_every_family() {
    let mut fam = [0usize; 3];
    for s in seeds() {
        let m = generate(family_of_seed(s), s).unwrap_or_else(|| panic!("seed {s} has no mission"));
        fam[m.scenario.family.expect("a generated family") as usize] += 1;
        assert!(m.unknown_on_path >= 1, "seed {s}: avoidance must have work to do");
    }
    assert_eq!(fam, [20, 20, 20]);
}

/// (seed, first 16 hex digits of the sha256 of the mission's world JSON and facts).
const GOLDEN: &[(u64, &str)] = &[
    (5000000, "fa72956e234dfdeb"),
    (5000001, "0f3b35eb7bcf7577"),
    (5000002, "e344111887d2e3de"),
    (5000003, "33ba12c681d2b830"),
    (5000004, "46a77f1a7954b38a"),
    (5000005, "5a4d9a2ec16b805a"),
    (5000006, "bf60f0fb22abea93"),
    (5000007, "c426a5316909664f"),
    (5000008, "0f41060b62e943c7"),
    (5000009, "c4654ea124f96741"),
    (5000010, "3d797b0d5aa14317"),
    (5000011, "b8f98a51248b0ef7"),
    (5000012, "a24fef2a6b504451"),
    (5000013, "69594ffb284a1619"),
    (5000014, "f11157b07a59543a"),
    (5000015, "15c8f8363d93d60c"),
    (5000016, "eb5102bd00e486bc"),
    (5000017, "2e374f97733e3aec"),
    (5000018, "9e6df22c1b019fb5"),
    (5000019, "fbc1251c2e70a4fd"),
    (5000020, "6eea1c27595abb90"),
    (5000021, "fddbee253402ae4c"),
    (5000022, "92c01c9f3798ed88"),
    (5000023, "f82a38ab9819bf73"),
    (5000024, "7e1ebe7843319f5f"),
    (5000025, "334ffb59aa750deb"),
    (5000026, "d3969ecd2cdfebb1"),
    (5000027, "0adb99ed9e0d8b1f"),
    (5000028, "c6f0f1ce83b1e304"),
    (5000029, "7b70bf27845f03c5"),
    (4000000, "3e72941c3d477385"),
    (4000001, "35fa995a1e7329f4"),
    (4000002, "ba6ac7f539a18c89"),
    (4000003, "5e36f46399824ace"),
    (4000004, "aa6c7109c4264720"),
    (4000005, "3c14ec4f89cb5089"),
    (4000006, "7a893257868b0751"),
    (4000007, "601011828adfa427"),
    (4000008, "0b2a02570e3fdfc3"),
    (4000009, "19d87f4830fee1bb"),
    (4000010, "493bf27c094ce7c8"),
    (4000011, "d4ac118c4854238b"),
    (4000012, "697f7886eec0b426"),
    (4000013, "81fb99cbe495a2cd"),
    (4000014, "3b4c6c1b2946781f"),
    (4000015, "db13140e394d1fd7"),
    (4000016, "505a227b9f198bac"),
    (4000017, "97aba690eb323d64"),
    (4000018, "6ce4eba53a508070"),
    (4000019, "1e4bb30f49a61c02"),
    (4000020, "214a8775fc36ea1c"),
    (4000021, "8a17efbfbb22aeba"),
    (4000022, "ab778cabe339682b"),
    (4000023, "df42bf24bd3e4770"),
    (4000024, "397d7bfc254af0de"),
    (4000025, "0f55f8c0557609e2"),
    (4000026, "4bc0abd9ee334c97"),
    (4000027, "8109f84a3d57af62"),
    (4000028, "68eba7945c336fdf"),
    (4000029, "60be5fd011e68542"),
];
