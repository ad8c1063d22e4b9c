//! The command-line tool's tests: its refusals and defaults, the README's commands, the training
//! and export tools, the Python package.
//! One test binary with a module per topic, so that the crates link once.

#[path = "../common/mod.rs"]
mod common;

mod build_sharing;
mod cli_defaults;
mod cli_errors;
mod doc_commands;
mod export_tool;
mod policy_data;
mod python_package;
mod readme;
