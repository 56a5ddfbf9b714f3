//! `cargo bench --bench gemm`: the same table as `avoid bench gemm`.

use avoid_everything::bench::gemm::{run, Options};
use avoid_everything::gpu::Gpu;

fn main() {
    let gpu = match Gpu::from_env() {
        Ok(g) => g,
        Err(e) => {
            eprintln!("gemm bench skipped: {e}");
            return;
        }
    };
    match run(&gpu, &Options::default(), |s| eprintln!("  {}", s.what)) {
        Ok(report) => print!("{report}"),
        Err(e) => eprintln!("gemm bench failed: {e}"),
    }
}
