//! A model whose card disagrees with the runtime (action table, decision interval, window,
//! tensor shapes, normalisation, kind) must be refused at start-up with an error naming the
//! field, before anything arms: flying a policy with a different action table or timing
//! means flying actions it never chose.

mod common;

use std::path::{Path, PathBuf};

use firmware_runtime::inference::backend::ModelError;
use firmware_runtime::inference::card::{self, ModelCard};
use firmware_runtime::inference::tract::TractBackend;

fn card_of(path: &Path) -> ModelCard {
    card::load(path).unwrap()
}

fn refused_field(result: Result<(), ModelError>) -> String {
    match result {
        Err(e @ ModelError::CardMismatch { .. }) | Err(e @ ModelError::Shape { .. }) => e.to_string(),
        other => panic!("expected a card mismatch, got {other:?}"),
    }
}

#[test]
fn card_mismatch_refused() {
    let models = common::test_models();
    let policy = models.join("avoid_policy.onnx");
    let encoder = models.join("encoder.onnx");
    let good = card_of(&policy);
    card::check_avoid_policy(&policy, &good).expect("exported policy card is accepted");
    card::check_encoder(&encoder, &card_of(&encoder)).expect("exported encoder card is accepted");

    let mut c = good.clone();
    c.action_table.as_mut().unwrap()[1].yaw_rate_rps = -0.25;
    assert!(refused_field(card::check_avoid_policy(&policy, &c)).contains("action_table"));
    let mut c = good.clone();
    c.decision_interval_s = Some(0.5);
    assert!(refused_field(card::check_avoid_policy(&policy, &c)).contains("decision_interval_s"));
    let mut c = good.clone();
    c.window = Some(4);
    assert!(refused_field(card::check_avoid_policy(&policy, &c)).contains("window"));
    let mut c = good.clone();
    c.inputs[0].shape = vec![1, 4, 256];
    assert!(refused_field(card::check_avoid_policy(&policy, &c)).contains("features"));
    let mut c = good.clone();
    c.outputs.retain(|o| o.name != "q");
    assert!(refused_field(card::check_avoid_policy(&policy, &c)).contains("`q`"));
    assert!(refused_field(card::check_avoid_policy(&encoder, &card_of(&encoder))).contains("kind"));

    let mut e = card_of(&encoder);
    e.normalisation.as_mut().unwrap().channel_order = "BGR".into();
    assert!(refused_field(card::check_encoder(&encoder, &e).map(|_| ())).contains("channel_order"));
    let mut e = card_of(&encoder);
    e.normalisation.as_mut().unwrap().std = vec![1.0, 0.0, 1.0];
    assert!(refused_field(card::check_encoder(&encoder, &e).map(|_| ())).contains("normalisation.std"));
}

/// The same refusal through the real loader, with the edited card on disk beside the model.
#[test]
fn backend_load_refuses_edited_card_on_disk() {
    let models = common::test_models();
    let dir = PathBuf::from(env!("CARGO_TARGET_TMPDIR")).join("card_mismatch_refused");
    let _ = std::fs::remove_dir_all(&dir);
    std::fs::create_dir_all(&dir).unwrap();
    for name in ["encoder", "avoid_policy"] {
        std::os::unix::fs::symlink(models.join(format!("{name}.onnx")), dir.join(format!("{name}.onnx"))).unwrap();
        std::fs::copy(models.join(format!("{name}.card.json")), dir.join(format!("{name}.card.json"))).unwrap();
    }
    let card_file = dir.join("avoid_policy.card.json");
    let mut json: serde_json::Value = serde_json::from_str(&std::fs::read_to_string(&card_file).unwrap()).unwrap();
    json["action_table"][0]["forward_mps"] = serde_json::json!(1.5);
    std::fs::write(&card_file, serde_json::to_string(&json).unwrap()).unwrap();
    let err = TractBackend::load(&dir.join("encoder.onnx"), &dir.join("avoid_policy.onnx")).err().expect("refused");
    let text = err.to_string();
    assert!(text.contains("action_table") && text.contains("avoid_policy.card.json"), "{text}");
}

/// A card whose recorded ONNX hash is not the file beside it is refused.
#[test]
fn card_beside_a_different_model_refused() {
    let models = common::test_models();
    let policy = models.join("avoid_policy.onnx");
    let mut c = card_of(&policy);
    if c.onnx.get("sha256").is_none() {
        eprintln!("card has no onnx.sha256; nothing to check");
        return;
    }
    card::check_file_hash(&policy, &c).expect("exported hash matches");
    c.onnx["sha256"] = serde_json::json!("00".repeat(32));
    assert!(refused_field(card::check_file_hash(&policy, &c)).contains("onnx.sha256"));
}
