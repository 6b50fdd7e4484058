//! The tools: the scenario runner (the project's main job), the master simulator, and the
//! bench helpers. `scenario` and `master` describe a run; `runner` closes the loop over the
//! embedded bus; `metrics` turns the ground truth into the paper's figures.

pub mod bench_send;
pub mod dbc_file;
pub mod fleet_files;
pub mod fleet_monte_carlo;
pub mod fleet_runner;
pub mod fleet_scale;
pub mod flood;
pub mod log_lines;
pub mod master;
pub mod metrics;
pub mod monte_carlo;
pub mod plot;
pub mod processes;
pub mod read_back;
pub mod report;
pub mod runner;
pub mod scenario;
pub mod stderr_log;
