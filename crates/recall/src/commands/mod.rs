//! One file per subcommand.

pub mod env;
pub mod train;
