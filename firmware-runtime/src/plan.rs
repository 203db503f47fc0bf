//! `flightd plan`: global path planning on a known map (paper 3.2). Work in progress.

use std::path::PathBuf;

/// Arguments of `flightd plan`.
#[derive(Debug, clap::Args)]
pub struct PlanArgs {
    /// Scenario file (JSON or TOML) whose known obstacles form the map.
    #[arg(long)]
    pub scenario: Option<PathBuf>,
}

/// Why planning failed.
#[derive(Debug, thiserror::Error)]
pub enum PlanCmdError {
    /// Not written yet.
    #[error("flightd plan is not implemented yet")]
    NotImplemented,
}

/// Runs the command.
pub fn run(_args: &PlanArgs) -> Result<(), PlanCmdError> {
    Err(PlanCmdError::NotImplemented)
}
