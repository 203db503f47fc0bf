//! `flightd verify-model` proves that tract computes what the exporter's framework computed
//! (max |diff| <= 1e-4 on the reference tensors), and fails loudly when it does not.

mod common;

use std::path::PathBuf;
use std::process::Command;

use firmware_runtime::inference::backend::ModelError;
use firmware_runtime::inference::npy;
use firmware_runtime::inference::verify::{verify_model, TOLERANCE};

#[test]
fn exported_models_match_their_references() {
    let models = common::test_models();
    for name in ["encoder", "avoid_policy"] {
        let report = verify_model(&models.join(format!("{name}.onnx"))).unwrap_or_else(|e| panic!("{e}"));
        assert!(report.outputs.iter().any(|o| o.name == if name == "encoder" { "features" } else { "q" }));
        assert!(report.outputs.iter().all(|o| o.max_abs_diff <= TOLERANCE));
    }
    let status = Command::new(env!("CARGO_BIN_EXE_flightd")).arg("verify-model").arg(models.join("avoid_policy.onnx")).status().unwrap();
    assert!(status.success());
}

#[test]
fn perturbed_reference_output_fails_verification() {
    let models = common::test_models();
    let dir = PathBuf::from(env!("CARGO_TARGET_TMPDIR")).join("verify_mismatch");
    let _ = std::fs::remove_dir_all(&dir);
    std::fs::create_dir_all(dir.join("avoid_policy.ref")).unwrap();
    std::os::unix::fs::symlink(models.join("avoid_policy.onnx"), dir.join("avoid_policy.onnx")).unwrap();
    std::fs::copy(models.join("avoid_policy.card.json"), dir.join("avoid_policy.card.json")).unwrap();
    let src = models.join("avoid_policy.ref");
    for entry in std::fs::read_dir(&src).unwrap() {
        let entry = entry.unwrap();
        std::fs::copy(entry.path(), dir.join("avoid_policy.ref").join(entry.file_name())).unwrap();
    }
    // Add 1e-3 to the last float of output_q.npy (little-endian f32 at the end of the file).
    let q_file = dir.join("avoid_policy.ref/output_q.npy");
    let mut bytes = std::fs::read(&q_file).unwrap();
    let before = npy::parse(&q_file, &bytes).unwrap();
    let n = bytes.len();
    let v = f32::from_le_bytes(bytes[n - 4..].try_into().unwrap()) + 1e-3;
    bytes[n - 4..].copy_from_slice(&v.to_le_bytes());
    std::fs::write(&q_file, &bytes).unwrap();
    assert_eq!(npy::parse(&q_file, &bytes).unwrap().shape, before.shape);

    match verify_model(&dir.join("avoid_policy.onnx")) {
        Err(ModelError::Mismatch { output, max_abs_diff, .. }) => {
            assert_eq!(output, "q");
            assert!(max_abs_diff > TOLERANCE);
        }
        other => panic!("expected a mismatch, got {other:?}"),
    }
    let status = Command::new(env!("CARGO_BIN_EXE_flightd")).arg("verify-model").arg(dir.join("avoid_policy.onnx")).status().unwrap();
    assert!(!status.success(), "verify-model must exit non-zero on mismatch");
}

/// Every model shipped in `onnx-models/` computes in tract what torch computed at export
/// (its `.ref/` tensors), within the same 1e-4.
#[test]
fn shipped_models_match_their_references() {
    let dir = firmware_runtime::config::workspace_root().join("onnx-models");
    let mut models: Vec<PathBuf> = std::fs::read_dir(&dir)
        .unwrap_or_else(|e| panic!("{}: {e}", dir.display()))
        .map(|e| e.unwrap().path())
        .filter(|p| p.extension().is_some_and(|x| x == "onnx"))
        .collect();
    models.sort();
    assert!(!models.is_empty(), "no shipped models in {}", dir.display());
    for model in &models {
        let report = verify_model(model).unwrap_or_else(|e| panic!("{e}"));
        for o in &report.outputs {
            assert!(o.max_abs_diff <= TOLERANCE, "{}: output {} differs from its reference by {}", model.display(), o.name, o.max_abs_diff);
        }
    }
}

/// The avoidance policy runs a fixed window from a zero LSTM state: a window gives the same Q
/// before and after another window ran (tract would otherwise carry the LSTM state over).
#[test]
fn avoid_policy_holds_no_lstm_state_between_runs() {
    use firmware_runtime::inference::tract::TractModel;
    let model = common::test_models().join("avoid_policy.onnx");
    let mut m = TractModel::load(&model, &[("features", vec![1, 5, 256])], &[]).unwrap_or_else(|e| panic!("{e}"));
    let a: Vec<f32> = (0..5 * 256).map(|i| ((i * 37) % 17) as f32 / 17.0).collect();
    let b: Vec<f32> = (0..5 * 256).map(|i| ((i * 11) % 7) as f32 / 7.0).collect();
    let first = m.run(&[&a]).unwrap()[0].clone();
    let other = m.run(&[&b]).unwrap()[0].clone();
    let again = m.run(&[&a]).unwrap()[0].clone();
    assert_ne!(first, other, "two different windows should score differently");
    assert_eq!(first, again, "the LSTM state leaked from one run into the next");
}
