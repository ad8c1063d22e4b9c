//! `humanflow info`: the adapter and its limits, and the kernel self-check.

use crate::CliResult;

/// Arguments of `info`.
#[derive(clap::Args)]
pub struct Args {
    /// Also run the kernel self-check against the f64 references.
    #[arg(long)]
    self_check: bool,
    /// Seed of the self-check's random data.
    #[arg(long, default_value_t = 1)]
    seed: u64,
}

/// Run it.
pub fn run(a: Args) -> CliResult {
    let gpu = humanflow::Gpu::new()?;
    println!("{}", gpu.report());
    if !a.self_check {
        return Ok(());
    }
    println!();
    println!(
        "kernel self-check (seed {}), error = max |got − ref| / (|ref| + rms(ref)):",
        a.seed
    );
    let results = humanflow::selfcheck::run(&gpu, a.seed)?;
    for r in &results {
        println!(
            "  {:<6} {:<34} error {:.2e}  (tolerance {:.0e})",
            if r.passed() { "ok" } else { "FAIL" },
            r.name,
            r.error,
            r.tolerance
        );
    }
    if results.iter().all(|r| r.passed()) {
        println!("all {} checks passed", results.len());
        Ok(())
    } else {
        println!("self-check FAILED");
        Err("the kernel self-check failed".into())
    }
}
