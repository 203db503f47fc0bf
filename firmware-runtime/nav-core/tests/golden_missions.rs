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
    (5000000, "0eb3e85d3534c97a"),
    (5000001, "daa496df4dce9044"),
    (5000002, "967e8408a03dedd0"),
    (5000003, "6e002fdfe282260b"),
    (5000004, "4cc873c3209c86d4"),
    (5000005, "5a4d9a2ec16b805a"),
    (5000006, "bf60f0fb22abea93"),
    (5000007, "60a59e78f4aa5b07"),
    (5000008, "74d8df884f13053b"),
    (5000009, "4304eb018e7eec45"),
    (5000010, "3d797b0d5aa14317"),
    (5000011, "b8f98a51248b0ef7"),
    (5000012, "45224153b041b3eb"),
    (5000013, "ce3942f146399125"),
    (5000014, "f11157b07a59543a"),
    (5000015, "13eee59218dbbf68"),
    (5000016, "77d122777e7cf38e"),
    (5000017, "476cd9c899bd04fe"),
    (5000018, "a41d3b7ecd476095"),
    (5000019, "fbc1251c2e70a4fd"),
    (5000020, "6d39919e23c2fa47"),
    (5000021, "e5b5163a33369969"),
    (5000022, "92c01c9f3798ed88"),
    (5000023, "7b19d7f24e395685"),
    (5000024, "1d6de31a7df7da57"),
    (5000025, "2b9e8d88ab68628c"),
    (5000026, "3ba016b0c469d00c"),
    (5000027, "0adb99ed9e0d8b1f"),
    (5000028, "22a6e1b2e04b0055"),
    (5000029, "f3cb1faa02795adb"),
    (4000000, "3e72941c3d477385"),
    (4000001, "499255c9d4bdc932"),
    (4000002, "68d65395292f467b"),
    (4000003, "0b282ec69817e529"),
    (4000004, "ddff77028639f97d"),
    (4000005, "5b033fe4238e0fc5"),
    (4000006, "7a893257868b0751"),
    (4000007, "33ef2895cc1280bb"),
    (4000008, "0b2a02570e3fdfc3"),
    (4000009, "ad991a5c587e9b5f"),
    (4000010, "493bf27c094ce7c8"),
    (4000011, "47c7a8c2750729b5"),
    (4000012, "14cb2ddec06392ab"),
    (4000013, "3b5cb0cb8e477823"),
    (4000014, "c6bcaf9a4e14a9c2"),
    (4000015, "5373850fb699d38d"),
    (4000016, "505a227b9f198bac"),
    (4000017, "97aba690eb323d64"),
    (4000018, "8f4d0d19a25eafe1"),
    (4000019, "3d923479af1cb8f6"),
    (4000020, "214a8775fc36ea1c"),
    (4000021, "78a8bb4302e9c80d"),
    (4000022, "66c1d7fb8f53b29d"),
    (4000023, "b03e7dc8cbd749b2"),
    (4000024, "397d7bfc254af0de"),
    (4000025, "20ce80463b2fde77"),
    (4000026, "4bc0abd9ee334c97"),
    (4000027, "8109f84a3d57af62"),
    (4000028, "0fd33bf79233de2f"),
    (4000029, "493debdcb039d703"),
];
