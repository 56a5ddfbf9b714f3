//! Progress on stderr: a bar on a terminal; anywhere else (CI, a log file,
//! a job scheduler) a plain line every few seconds — items done, rate, ETA
//! — so that a hang can be told from work. `-q` silences both.

use std::io::IsTerminal;
use std::time::{Duration, Instant};

use indicatif::{ProgressBar, ProgressDrawTarget, ProgressStyle};

/// Seconds between plain lines (`AVOID_PROGRESS_EVERY` overrides, for tests).
const PLAIN_EVERY_S: f64 = 5.0;

/// A bar over `len` items (set_length may change it later).
pub fn bar(quiet: bool, len: usize) -> ProgressBar {
    if quiet {
        return ProgressBar::hidden();
    }
    let bar = ProgressBar::new(len as u64);
    bar.set_style(
        ProgressStyle::with_template("{bar:30} {pos}/{len} {msg}").expect("valid template"),
    );
    plain_when_not_a_terminal(bar)
}

/// Moves a bar over a run's steps to `step`. The first move also restarts
/// the rate: a resumed run's first report jumps from 0 to its checkpoint's
/// step, which is not work done now.
pub fn advance_to(bar: &ProgressBar, step: u64) {
    let first = bar.position() == 0;
    bar.set_position(step);
    if first {
        bar.reset_eta();
    }
}

/// A spinner for work of unknown length.
pub fn spinner(quiet: bool) -> ProgressBar {
    if quiet {
        return ProgressBar::hidden();
    }
    let bar = ProgressBar::new_spinner();
    if std::io::stderr().is_terminal() {
        bar.enable_steady_tick(Duration::from_millis(200));
        return bar;
    }
    plain_when_not_a_terminal(bar)
}

fn plain_when_not_a_terminal(bar: ProgressBar) -> ProgressBar {
    if std::io::stderr().is_terminal() {
        return bar;
    }
    bar.set_draw_target(ProgressDrawTarget::hidden());
    let every = std::env::var("AVOID_PROGRESS_EVERY")
        .ok()
        .and_then(|s| s.parse::<f64>().ok())
        .filter(|s| s.is_finite() && *s > 0.0)
        .unwrap_or(PLAIN_EVERY_S);
    let every = Duration::from_secs_f64(every);
    let weak = bar.downgrade();
    // The reporter holds only a weak handle: it ends with the bar.
    std::thread::spawn(move || {
        let mut last = Instant::now();
        loop {
            std::thread::sleep(Duration::from_millis(100).min(every));
            let Some(bar) = weak.upgrade() else { break };
            if bar.is_finished() {
                break;
            }
            if last.elapsed() >= every {
                eprintln!("{}", plain_line(&bar));
                last = Instant::now();
            }
        }
    });
    bar
}

/// "eval: 12/64 (3.1/s, ETA 17 s)"; without a length "gen: 12 done after 40 s",
/// or for a spinner "rollout step 65/70 (10 s in)".
fn plain_line(bar: &ProgressBar) -> String {
    let msg = bar.message();
    let what = if msg.is_empty() {
        "progress".to_string()
    } else {
        msg
    };
    let done = bar.position();
    match bar.length().filter(|&n| n > 0) {
        Some(total) => format!(
            "{what}: {done}/{total} ({:.2}/s, ETA {:.0} s)",
            bar.per_sec(),
            bar.eta().as_secs_f64()
        ),
        // A spinner counts nothing: its message says where the work is.
        None if done == 0 => format!("{what} ({:.0} s in)", bar.elapsed().as_secs_f64()),
        None => format!(
            "{what}: {done} done after {:.0} s",
            bar.elapsed().as_secs_f64()
        ),
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_plain_line_names_the_work_and_how_far_it_is() {
        let bar = ProgressBar::hidden();
        bar.set_length(64);
        bar.set_position(12);
        bar.set_message("eval");
        let line = plain_line(&bar);
        assert!(line.starts_with("eval: 12/64 ("), "{line}");
        assert!(line.contains("/s, ETA"), "{line}");
        let open = ProgressBar::hidden();
        open.set_length(0);
        assert!(
            plain_line(&open).starts_with("progress (0 s in)"),
            "{}",
            plain_line(&open)
        );
        open.set_position(3);
        assert!(plain_line(&open).starts_with("progress: 3 done after"));
    }
}
