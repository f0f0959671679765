//! MuJoCo's warnings (an unstable simulation, a contact buffer full) go to standard error and a
//! counter instead of `MUJOCO_LOG.TXT` in the user's current folder, which MuJoCo writes when no
//! warning handler is installed.

use std::ffi::{CStr, c_char};
use std::sync::Once;
use std::sync::atomic::{AtomicUsize, Ordering};

/// Warnings printed in full; later ones are only counted.
const PRINTED: usize = 5;

static COUNT: AtomicUsize = AtomicUsize::new(0);
static INSTALL: Once = Once::new();

/// Installs the handler, once per process (every [`super::sim::Sim`] does).
pub(crate) fn install() {
    INSTALL.call_once(|| {
        // SAFETY: `mju_user_warning` is MuJoCo's documented hook, a plain function pointer that
        // MuJoCo reads when it warns; it is written once here, before this process's first
        // simulation exists, and the handler is a `extern "C"` function that lives for the
        // program's lifetime and does not unwind.
        #[allow(unsafe_code)]
        unsafe {
            mujoco_rs::mujoco_c::mju_user_warning = Some(on_warning);
        }
    });
}

/// MuJoCo warnings so far in this process.
pub fn count() -> usize {
    COUNT.load(Ordering::Relaxed)
}

extern "C" fn on_warning(msg: *const c_char) {
    let n = COUNT.fetch_add(1, Ordering::Relaxed) + 1;
    if n <= PRINTED {
        let text = if msg.is_null() {
            String::from("(no message)")
        } else {
            // SAFETY: MuJoCo passes a NUL-terminated message that stays valid during the call.
            #[allow(unsafe_code)]
            unsafe { CStr::from_ptr(msg) }.to_string_lossy().into_owned()
        };
        let more = if n == PRINTED { " (further MuJoCo warnings are counted, not printed)" } else { "" };
        eprintln!("MuJoCo warning: {}{more}", text.trim());
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_warning_is_counted_and_writes_no_log_file() {
        let _ = super::super::BenchEnv::new("reach", super::super::Setting::clean()).unwrap();
        let before = count();
        let cwd = std::env::current_dir().unwrap();
        let log = cwd.join("MUJOCO_LOG.TXT");
        let existed = log.exists();
        // SAFETY: a NUL-terminated message without format directives, as MuJoCo's own calls pass.
        #[allow(unsafe_code)]
        unsafe {
            mujoco_rs::mujoco_c::mju_warning(c"tempowam test warning".as_ptr());
        }
        assert_eq!(count(), before + 1);
        assert_eq!(log.exists(), existed, "no MUJOCO_LOG.TXT written");
    }
}
