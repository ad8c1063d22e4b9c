//! The training code on a tiny config (tools/train/test_train.py), in a test binary of its own:
//! its data-parallel part runs two torchrun ranks, which want the machine's cores to themselves
//! rather than beside the CLI tests.

#[path = "../common/mod.rs"]
mod common;

mod training;
