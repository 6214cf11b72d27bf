//! The subcommands of the `dmio` command line.
