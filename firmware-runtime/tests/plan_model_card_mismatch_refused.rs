//! A planner model whose card disagrees with the runtime (kind, `maps`/`q` shapes, window, the
//! 12-heading table) or whose file is not the one the card describes is refused with a message
//! naming the card file, the field and the fix, before it plans: a network trained with
//! other headings would be steered by actions it never chose.

mod plan_support;

use std::path::{Path, PathBuf};

use firmware_runtime::inference::card;
use firmware_runtime::plan::model::{check_planner_card, expected_headings, load_planner_card};
use plan_support::*;

static COUNT: std::sync::atomic::AtomicUsize = std::sync::atomic::AtomicUsize::new(0);

/// The test planner linked into `dir`, with an editable copy of its card.
fn copy_model(dir: &Path) -> PathBuf {
    let model = planner_model();
    let onnx = dir.join("planner.onnx");
    std::os::unix::fs::symlink(&model, &onnx).unwrap();
    std::fs::copy(card::card_path(&model), card::card_path(&onnx)).unwrap();
    onnx
}

fn edit_card(onnx: &Path, edit: impl FnOnce(&mut serde_json::Value)) {
    let path = card::card_path(onnx);
    let mut json: serde_json::Value = serde_json::from_str(&std::fs::read_to_string(&path).unwrap()).unwrap();
    edit(&mut json);
    std::fs::write(&path, serde_json::to_string(&json).unwrap()).unwrap();
}

fn refusal(field: &str, edit: impl FnOnce(&mut serde_json::Value)) -> String {
    let tag: String = field.chars().filter(char::is_ascii_alphanumeric).collect();
    let dir = scratch(&format!("card_{tag}_{}", COUNT.fetch_add(1, std::sync::atomic::Ordering::Relaxed)));
    let onnx = copy_model(&dir);
    edit_card(&onnx, edit);
    let (c, headings) = load_planner_card(&onnx).unwrap();
    let err = check_planner_card(&card::card_path(&onnx), &c, headings.as_deref()).expect_err(field).to_string();
    assert!(err.contains(field) && err.contains("planner.card.json"), "{field}: {err}");
    err
}

#[test]
fn plan_model_card_mismatch_refused() {
    // The exported card is accepted and its heading table is nav_core's.
    let model = planner_model();
    let (c, headings) = load_planner_card(&model).unwrap();
    check_planner_card(&card::card_path(&model), &c, headings.as_deref()).unwrap_or_else(|e| panic!("{e}"));
    assert_eq!(headings.unwrap().len(), expected_headings().len());

    let err = refusal("headings", |j| j["headings"][3]["d_col_px"] = (-7.0).into());
    assert!(err.contains("train export"), "{err}");
    refusal("headings", |j| {
        j["headings"].as_array_mut().unwrap().truncate(8);
    });
    refusal("headings", |j| {
        j.as_object_mut().unwrap().remove("headings");
    });
    refusal("kind", |j| j["kind"] = "avoid_policy".into());
    refusal("maps", |j| j["inputs"][0]["shape"] = serde_json::json!([1, 4, 3, 120, 160]));
    refusal("`q`", |j| j["outputs"][0]["shape"] = serde_json::json!([1, 5]));
    refusal("window", |j| j["window"] = 4.into());
}

#[test]
fn plan_cli_refuses_mismatching_model_naming_file_and_fix() {
    let dir = scratch("cli_card");
    let onnx = copy_model(&dir);
    edit_card(&onnx, |j| j["headings"][0]["d_row_px"] = 7.0.into());
    let [sn, se] = ned_args((60.0, 20.0));
    let [gn, ge] = ned_args((60.0, 140.0));
    let map = write_map(&dir, "map.png", &nav_core::raster::GridMap::new());
    let args = ["--map", map.to_str().unwrap(), "--start", &sn, &se, "--goal", &gn, &ge, "--model"];
    let run = flightd_plan(&dir, &[&args[..], &[onnx.to_str().unwrap()]].concat());
    run.assert_refused(&["planner.card.json", "headings", "train export"]);

    // The avoidance policy is not a planner.
    let avoid = planner_model().with_file_name("avoid_policy.onnx");
    let run = flightd_plan(&dir, &[&args[..], &[avoid.to_str().unwrap()]].concat());
    run.assert_refused(&["avoid_policy.card.json", "kind"]);
    assert_eq!(run.stderr.matches("card field `kind`").count(), 1, "said once: {}", run.stderr);

    // A card whose recorded sha256 is not the file beside it.
    edit_card(&onnx, |j| {
        j["headings"] = serde_json::to_value(expected_headings()).unwrap();
        j["onnx"]["sha256"] = "00".repeat(32).into();
    });
    let run = flightd_plan(&dir, &[&args[..], &[onnx.to_str().unwrap()]].concat());
    run.assert_refused(&["onnx.sha256"]);

    // No model at all: the message says how to get one.
    let run = flightd_plan(&dir, &[&args[..], &["/nonexistent/planner.onnx"]].concat());
    run.assert_refused(&["/nonexistent/planner.onnx", "not found", "--model", "train export"]);
}
