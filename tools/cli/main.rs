//! `humanflow`: the command line around the engine.

use std::process::ExitCode;

use clap::{Parser, Subcommand};
use humanflow::{selfcheck, Gpu};

#[derive(Parser)]
#[command(name = "humanflow", version, about = "HumanFlow GPU inference engine")]
struct Cli {
    #[command(subcommand)]
    command: Command,
}

#[derive(Subcommand)]
enum Command {
    /// Print the adapter, backend, driver and the limits that matter.
    ///
    /// The adapter is chosen by WGPU_BACKEND, WGPU_ADAPTER_NAME and WGPU_POWER_PREF; without a
    /// hardware GPU the software adapter (e.g. lavapipe) is used.
    Info {
        /// Also run the kernel self-check against the f64 references.
        #[arg(long)]
        self_check: bool,
        /// Seed of the self-check's random data.
        #[arg(long, default_value_t = 1)]
        seed: u64,
    },
}

fn main() -> ExitCode {
    let cli = Cli::parse();
    match cli.command {
        Command::Info { self_check, seed } => info(self_check, seed),
    }
}

fn info(self_check: bool, seed: u64) -> ExitCode {
    let gpu = match Gpu::new() {
        Ok(g) => g,
        Err(e) => {
            eprintln!("error: {e}");
            return ExitCode::FAILURE;
        }
    };
    println!("{}", gpu.report());
    if !self_check {
        return ExitCode::SUCCESS;
    }
    println!();
    println!("kernel self-check (seed {seed}), error = max |got − ref| / (|ref| + rms(ref)):");
    match selfcheck::run(&gpu, seed) {
        Ok(results) => {
            let mut ok = true;
            for r in &results {
                println!(
                    "  {:<6} {:<34} error {:.2e}  (tolerance {:.0e})",
                    if r.passed() { "ok" } else { "FAIL" },
                    r.name,
                    r.error,
                    r.tolerance
                );
                ok &= r.passed();
            }
            if ok {
                println!("all {} checks passed", results.len());
                ExitCode::SUCCESS
            } else {
                println!("self-check FAILED");
                ExitCode::FAILURE
            }
        }
        Err(e) => {
            eprintln!("error: {e}");
            ExitCode::FAILURE
        }
    }
}
