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
    /// Check the engine against a golden file written by `tools/export.py --golden` (or by your
    /// own reference): runs every group the file holds and prints the max abs and relative
    /// error of each output; exits non-zero above the tolerance.
    Verify {
        /// Engine weights file (.safetensors from tools/export.py).
        weights: std::path::PathBuf,
        /// Golden file (.safetensors).
        golden: std::path::PathBuf,
        /// Largest relative error allowed: max |engine − reference| / max |reference|.
        #[arg(long, default_value_t = 1e-4)]
        tolerance: f64,
    },
}

fn main() -> ExitCode {
    let cli = Cli::parse();
    match cli.command {
        Command::Info { self_check, seed } => info(self_check, seed),
        Command::Verify {
            weights,
            golden,
            tolerance,
        } => verify(&weights, &golden, tolerance),
    }
}

fn verify(weights: &std::path::Path, golden: &std::path::Path, tolerance: f64) -> ExitCode {
    let run = || -> humanflow::Result<bool> {
        let gpu = Gpu::new()?;
        let w = humanflow::weights::Weights::load(weights)?;
        let g = humanflow::verify::Golden::load(golden)?;
        println!(
            "adapter {}; weights {} ({} tensors); golden groups: {}",
            gpu.adapter_name(),
            weights.display(),
            w.len(),
            g.groups().join(", ")
        );
        let t0 = std::time::Instant::now();
        let model = humanflow::models::humanflow::HumanFlow::load(&gpu, &w)?;
        let results = humanflow::verify::verify(&gpu, &model, &g)?;
        println!(
            "{:<24} {:>10} {:>12} {:>12}  ",
            "output", "values", "max abs", "relative"
        );
        let mut ok = true;
        for r in &results {
            let pass = r.relative <= tolerance;
            ok &= pass;
            println!(
                "{:<24} {:>10} {:>12.3e} {:>12.3e}  {}",
                r.output,
                r.values,
                r.max_abs,
                r.relative,
                if pass { "ok" } else { "FAIL" }
            );
        }
        println!("relative = max |engine − reference| / max |reference|; tolerance {tolerance:.0e}; {:.1} s", t0.elapsed().as_secs_f64());
        Ok(ok)
    };
    match run() {
        Ok(true) => ExitCode::SUCCESS,
        Ok(false) => {
            println!("verify FAILED");
            ExitCode::FAILURE
        }
        Err(e) => {
            eprintln!("error: {e}");
            ExitCode::from(2)
        }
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
