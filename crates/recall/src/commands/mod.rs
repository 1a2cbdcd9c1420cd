//! One file per subcommand, and `run_selection`, the runs `table` and `plot` read.

pub mod bench;
pub mod bench_fleet;
pub mod bench_net;
pub mod bench_scaling;
pub mod bench_snapshot;
pub mod cli_reference;
pub mod env;
pub mod eval;
pub mod experiment;
pub mod export;
pub mod health;
pub mod plot;
pub mod roles;
pub mod run_selection;
pub mod shutdown;
pub mod table;
pub mod train;
pub mod watch;
