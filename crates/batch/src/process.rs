//! Child processes and the files they share: locks, logs, exit statuses.
use crate::error::{Error, Result};
use std::fs::{File, OpenOptions};
use std::io::Write;
use std::path::{Path, PathBuf};
use std::process::ExitStatus;

/// An exclusive lock on a file (`flock`), released when dropped or when the process dies, so a
/// crashed holder never leaves a stale lock behind.
pub struct Lock {
    _file: File,
}

impl Lock {
    /// Takes the lock, or returns None when another process holds it.
    pub fn try_acquire(path: &Path) -> Result<Option<Lock>> {
        if let Some(dir) = path.parent() {
            std::fs::create_dir_all(dir).map_err(|e| Error::io(dir, e))?;
        }
        let file =
            OpenOptions::new().create(true).truncate(false).write(true).open(path).map_err(|e| Error::io(path, e))?;
        use std::os::fd::AsRawFd;
        // SAFETY: flock on a descriptor this function owns; LOCK_NB makes it return at once.
        let rc = unsafe { libc::flock(file.as_raw_fd(), libc::LOCK_EX | libc::LOCK_NB) };
        if rc == 0 {
            return Ok(Some(Lock { _file: file }));
        }
        let err = std::io::Error::last_os_error();
        if err.raw_os_error() == Some(libc::EWOULDBLOCK) {
            Ok(None)
        } else {
            Err(Error::io(path, err))
        }
    }

    /// Whether some process holds the lock now.
    pub fn is_held(path: &Path) -> bool {
        if !path.exists() {
            return false;
        }
        matches!(Lock::try_acquire(path), Ok(None))
    }
}

/// A log file opened for appending; each writer's lines land whole after the others'.
pub fn open_log(path: &Path) -> Result<File> {
    if let Some(dir) = path.parent() {
        std::fs::create_dir_all(dir).map_err(|e| Error::io(dir, e))?;
    }
    OpenOptions::new().create(true).append(true).open(path).map_err(|e| Error::io(path, e))
}

/// Appends one line to a log.
pub fn log_line(log: &mut File, path: &Path, line: &str) -> Result<()> {
    writeln!(log, "{line}").map_err(|e| Error::io(path, e))
}

/// The last `n` non-empty lines of a log (fewer when it is shorter; none when it is missing).
pub fn last_lines(path: &Path, n: usize) -> Vec<String> {
    let Ok(bytes) = std::fs::read(path) else { return Vec::new() };
    // Progress bars that drew to a file leave carriage returns: keep each line's final state.
    let text = String::from_utf8_lossy(&bytes);
    let lines: Vec<&str> = text
        .lines()
        .map(|l| l.rsplit('\r').find(|s| !s.trim().is_empty()).unwrap_or(""))
        .map(str::trim_end)
        .filter(|l| !l.trim().is_empty())
        .collect();
    lines[lines.len().saturating_sub(n)..].iter().map(|l| l.to_string()).collect()
}

/// How a process ended, in words: "exit code 3", "killed by signal 9".
pub fn describe(status: ExitStatus) -> String {
    if let Some(code) = status.code() {
        return format!("exit code {code}");
    }
    use std::os::unix::process::ExitStatusExt;
    match status.signal() {
        Some(9) => "killed by signal 9 (SIGKILL: out of memory, or stopped by the scheduler)".into(),
        Some(sig) => format!("killed by signal {sig}"),
        None => "ended abnormally".into(),
    }
}

/// A command line as it would be typed, for logs and records.
pub fn shown(program: &Path, args: &[String]) -> Vec<String> {
    std::iter::once(program.display().to_string()).chain(args.iter().cloned()).collect()
}

/// Quotes a word for a POSIX shell when it needs it.
pub fn shell_quote(word: &str) -> String {
    let plain = !word.is_empty()
        && word.chars().all(|c| {
            c.is_ascii_alphanumeric() || matches!(c, '-' | '_' | '.' | '/' | ':' | '=' | ',' | '+' | '%' | '@')
        });
    if plain {
        word.to_string()
    } else {
        format!("'{}'", word.replace('\'', "'\\''"))
    }
}

/// The threads each of `jobs` concurrent tasks may use on this machine.
pub fn threads_per_task(jobs: usize) -> usize {
    let cores = std::thread::available_parallelism().map_or(1, |n| n.get());
    (cores / jobs.max(1)).max(1)
}

/// The `planeforge` program children run: this process's own executable.
pub fn current_exe() -> Result<PathBuf> {
    std::env::current_exe().map_err(|e| Error::Invalid(format!("cannot find the planeforge program itself: {e}")))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_lock_excludes_a_second_holder_until_dropped() {
        let dir = tempfile::tempdir().unwrap();
        let path = dir.path().join("x/lock");
        assert!(!Lock::is_held(&path));
        let held = Lock::try_acquire(&path).unwrap().expect("free");
        assert!(Lock::try_acquire(&path).unwrap().is_none(), "flock is per open file, so a second open conflicts");
        assert!(Lock::is_held(&path));
        drop(held);
        assert!(Lock::try_acquire(&path).unwrap().is_some());
    }

    #[test]
    fn last_lines_skip_blanks_and_keep_the_final_state_of_redrawn_lines() {
        let dir = tempfile::tempdir().unwrap();
        let path = dir.path().join("log");
        std::fs::write(&path, "a\n\nb\r  \n 10%\r 50%\r100%\nc\n").unwrap();
        assert_eq!(last_lines(&path, 3), vec!["b", "100%", "c"]);
        assert_eq!(last_lines(&path, 10).len(), 4);
        assert!(last_lines(&dir.path().join("none"), 3).is_empty());
    }

    #[test]
    fn shell_quoting() {
        assert_eq!(shell_quote("/a/b-c_d.toml"), "/a/b-c_d.toml");
        assert_eq!(shell_quote("a b"), "'a b'");
        assert_eq!(shell_quote("it's"), "'it'\\''s'");
        assert_eq!(shell_quote(""), "''");
        assert_eq!(shell_quote("$HOME"), "'$HOME'");
    }
}
