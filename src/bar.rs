//! The progress bar every long command draws.

use indicatif::{ProgressBar, ProgressDrawTarget, ProgressStyle};

/// A bar of `len` steps, drawn on standard error when `show` and hidden otherwise; `template`
/// is what follows the bar itself (indicatif's keys: `{pos}`, `{len}`, `{msg}`, `{eta}`, ...).
pub fn progress_bar(len: usize, show: bool, template: &str) -> ProgressBar {
    let target = if show { ProgressDrawTarget::stderr() } else { ProgressDrawTarget::hidden() };
    let bar = ProgressBar::with_draw_target(Some(len as u64), target);
    bar.set_style(ProgressStyle::with_template(&format!("{{bar:40}} {template}")).expect("a valid template"));
    bar
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_hidden_bar_still_counts() {
        let bar = progress_bar(10, false, "{pos}/{len} episodes  eta {eta}");
        bar.inc(3);
        assert_eq!((bar.position(), bar.length()), (3, Some(10)));
        assert!(bar.is_hidden());
    }
}
