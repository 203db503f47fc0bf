//! Shared helpers of the `plan_*` tests: the exported planner test model, map pictures in a
//! per-test folder, and running `flightd plan` as a user would.
#![allow(dead_code)]

use std::path::{Path, PathBuf};
use std::process::Command;

use firmware_runtime::plan::known_map::write_map_png;
use nav_core::raster::{GridMap, MapFrame};

/// Resolution the picture-map tests use, m per px (the `--map` default).
pub const M_PER_PX: f32 = 0.5;

/// The frame of a picture map with the default centre (0, 0) and resolution: pixel (row, col)
/// is at north 30 - 0.5 row, east -40 + 0.5 col.
pub fn frame() -> MapFrame {
    MapFrame::centred(0.0, 0.0, M_PER_PX)
}

/// Map px (row, col) -> the `NORTH_M EAST_M` argument pair.
pub fn ned_args(px: (f32, f32)) -> [String; 2] {
    let (n, e) = frame().to_m(px.0, px.1);
    [n.to_string(), e.to_string()]
}

/// The exported planner test model: `$FLIGHTD_TEST_MODELS/planner.onnx`, default
/// `<workspace>/target/test-models`. Panics with the export command when missing.
pub fn planner_model() -> PathBuf {
    test_model("planner")
}

/// The same test planner's streaming form, `planner_stream.onnx` beside it.
pub fn planner_stream_model() -> PathBuf {
    test_model("planner_stream")
}

fn test_model(name: &str) -> PathBuf {
    let dir = std::env::var_os("FLIGHTD_TEST_MODELS")
        .map(PathBuf::from)
        .unwrap_or_else(|| firmware_runtime::config::workspace_root().join("target/test-models"));
    for f in [format!("{name}.onnx"), format!("{name}.card.json")] {
        if !dir.join(&f).exists() {
            panic!(
                "planner test model missing: {} not found.\nExport it first (scripts/test.sh does this):\n  \
                 .venv/bin/python -m train export --init random --seed 0 --out {}\nor point FLIGHTD_TEST_MODELS at such a folder.",
                dir.join(&f).display(),
                dir.display()
            );
        }
    }
    dir.join(format!("{name}.onnx"))
}

/// A fresh folder for one test under the cargo target tmpdir.
pub fn scratch(name: &str) -> PathBuf {
    let dir = PathBuf::from(env!("CARGO_TARGET_TMPDIR")).join("plan").join(name);
    let _ = std::fs::remove_dir_all(&dir);
    std::fs::create_dir_all(&dir).unwrap();
    dir
}

/// Writes `grid` as a map picture `dir/name`.
pub fn write_map(dir: &Path, name: &str, grid: &GridMap) -> PathBuf {
    let path = dir.join(name);
    write_map_png(&path, grid).unwrap();
    path
}

/// A checked-in file under `tests/vectors/plan/`.
pub fn vector(name: &str) -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("tests/vectors/plan").join(name)
}

/// What one `flightd plan` run did.
#[derive(Debug)]
pub struct Run {
    /// Exit status.
    pub success: bool,
    /// Exit code.
    pub code: Option<i32>,
    /// Standard output.
    pub stdout: String,
    /// Standard error.
    pub stderr: String,
}

impl Run {
    /// The JSON object on the last line of stdout.
    pub fn json(&self) -> serde_json::Value {
        let last = self.stdout.lines().last().unwrap_or_else(|| panic!("no stdout; stderr:\n{}", self.stderr));
        serde_json::from_str(last).unwrap_or_else(|e| panic!("last stdout line is not JSON ({e}): {last}"))
    }

    /// Asserts a refusal: non-zero exit, no panic, no JSON, and `needles` in the message.
    pub fn assert_refused(&self, needles: &[&str]) {
        assert!(!self.success, "expected a non-zero exit; stdout:\n{}\nstderr:\n{}", self.stdout, self.stderr);
        assert_eq!(self.code, Some(1), "refusals exit 1, not a crash; stderr:\n{}", self.stderr);
        assert!(!self.stderr.contains("panicked"), "{}", self.stderr);
        assert!(self.stdout.trim().is_empty(), "a refused request prints no plan: {}", self.stdout);
        for n in needles {
            assert!(self.stderr.contains(n), "message lacks {n:?}:\n{}", self.stderr);
        }
    }
}

/// Runs `flightd plan ARGS` in `dir`.
pub fn flightd_plan(dir: &Path, args: &[&str]) -> Run {
    let out = Command::new(env!("CARGO_BIN_EXE_flightd")).arg("plan").args(args).current_dir(dir).output().unwrap();
    Run {
        success: out.status.success(),
        code: out.status.code(),
        stdout: String::from_utf8_lossy(&out.stdout).into_owned(),
        stderr: String::from_utf8_lossy(&out.stderr).into_owned(),
    }
}

/// Reads a PNG's (width, height).
pub fn png_size(path: &Path) -> (u32, u32) {
    let decoder = png::Decoder::new(std::io::BufReader::new(std::fs::File::open(path).unwrap()));
    let reader = decoder.read_info().unwrap();
    let info = reader.info();
    (info.width, info.height)
}

#[derive(clap::Parser)]
struct Wrap {
    #[command(flatten)]
    args: firmware_runtime::plan::PlanArgs,
}

/// `flightd plan ARGS` parsed as the binary parses them (for the library-level tests).
pub fn parse_args(args: &[&str]) -> firmware_runtime::plan::PlanArgs {
    use clap::Parser;
    Wrap::try_parse_from(std::iter::once("plan").chain(args.iter().copied())).unwrap_or_else(|e| panic!("{e}")).args
}
