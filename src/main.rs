//! `phasedp`: parses the command line, runs the library, prints errors.

use clap::Parser;
use std::process::ExitCode;

fn main() -> ExitCode {
    env_logger::Builder::from_env(env_logger::Env::default().default_filter_or("warn")).init();
    quiet_vulkan_probe();
    let cli = phasedp::cli::Cli::parse();
    match phasedp::cli::run(cli) {
        Ok(()) => ExitCode::SUCCESS,
        Err(e) => {
            eprintln!("phasedp: {e}");
            ExitCode::from(match e {
                phasedp::Error::Cancelled => 130,
                e if e.is_invalid_input() => 2,
                _ => 1,
            })
        }
    }
}

/// The software Vulkan driver prints "error: XDG_RUNTIME_DIR is invalid" on every probe when the
/// variable is unset or names no directory: point it at a private one first (while the process
/// has one thread, so setting the environment is safe).
fn quiet_vulkan_probe() {
    let valid =
        std::env::var_os("XDG_RUNTIME_DIR").is_some_and(|d| std::path::Path::new(&d).is_dir());
    if !valid {
        // SAFETY: getuid cannot fail.
        let uid = unsafe { libc::getuid() };
        let dir = std::env::temp_dir().join(format!("phasedp-runtime-{uid}"));
        if std::fs::create_dir_all(&dir).is_ok() {
            #[cfg(unix)]
            {
                use std::os::unix::fs::PermissionsExt;
                let _ = std::fs::set_permissions(&dir, std::fs::Permissions::from_mode(0o700));
            }
            std::env::set_var("XDG_RUNTIME_DIR", &dir);
        }
    }
}
