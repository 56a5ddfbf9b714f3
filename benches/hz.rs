//! `cargo bench --bench hz`: the same table as `avoid bench hz` (the paper's
//! models; batches from AVOID_HZ_BATCHES, default 1,16,64,256).

use avoid_everything::bench::hz::{run, Options};
use avoid_everything::gpu::Gpu;

fn main() {
    let gpu = match Gpu::from_env() {
        Ok(g) => g,
        Err(e) => {
            eprintln!("hz bench skipped: {e}");
            return;
        }
    };
    let batches: Vec<usize> = std::env::var("AVOID_HZ_BATCHES")
        .unwrap_or_else(|_| "1,16,64,256".into())
        .split(',')
        .filter_map(|b| b.trim().parse().ok())
        .collect();
    match run(&gpu, &Options::paper(20, batches), |s| eprintln!("  {s}")) {
        Ok(report) => print!("{report}"),
        Err(e) => eprintln!("hz bench failed: {e}"),
    }
}
