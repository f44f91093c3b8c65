//! The review lock: `<project>.lock` beside the project, created with `create_new` (atomic on
//! every local filesystem) and holding who reviews (operator, host, pid, time). SQLite's own
//! locking keeps the file consistent, but two reviewers interleaving commits would each review
//! a stale queue; the lock turns that into a clear message. A lock whose process is gone (a
//! `kill -9`, a crash) on this host is taken over with a warning.
use crate::error::{Error, Result};
use serde::{Deserialize, Serialize};
use std::io::Write;
use std::path::{Path, PathBuf};

/// What the lock file says.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct LockInfo {
    pub operator: String,
    pub host: String,
    pub pid: u32,
    pub time: String,
}

/// A held lock; the file is removed on drop (if it is still ours).
#[derive(Debug)]
pub struct ReviewLock {
    path: PathBuf,
    info: LockInfo,
    /// Set when a stale lock was taken over: the message to show the operator.
    pub warning: Option<String>,
}

/// `project.gpkg` → `project.gpkg.lock`.
pub fn lock_path(project: &Path) -> PathBuf {
    let mut p = project.as_os_str().to_owned();
    p.push(".lock");
    PathBuf::from(p)
}

/// This machine's name (Linux: the kernel's; elsewhere the environment's).
pub fn host_name() -> String {
    std::fs::read_to_string("/proc/sys/kernel/hostname")
        .ok()
        .map(|s| s.trim().to_string())
        .filter(|s| !s.is_empty())
        .or_else(|| std::env::var("HOSTNAME").ok().filter(|s| !s.is_empty()))
        .or_else(|| std::env::var("COMPUTERNAME").ok().filter(|s| !s.is_empty()))
        .unwrap_or_else(|| "localhost".into())
}

/// Whether process `pid` runs on this host. Without `/proc` we cannot tell, so it counts as alive
/// (a false "busy" is recoverable by deleting the lock; a false "stale" is not).
fn alive(pid: u32) -> bool {
    if !Path::new("/proc/self").exists() {
        return true;
    }
    match std::fs::read_to_string(format!("/proc/{pid}/stat")) {
        // A zombie (state Z) has exited; it only waits for its parent to reap it.
        Ok(stat) => stat.rsplit_once(')').map(|(_, rest)| !rest.trim_start().starts_with('Z')).unwrap_or(true),
        Err(_) => false,
    }
}

impl ReviewLock {
    /// Takes the lock of `project` for `operator`.
    pub fn acquire(project: &Path, operator: &str) -> Result<ReviewLock> {
        let path = lock_path(project);
        let info = LockInfo {
            operator: operator.to_string(),
            host: host_name(),
            pid: std::process::id(),
            time: super::schema::now(),
        };
        let text = serde_json::to_string_pretty(&info).unwrap_or_default() + "\n";
        let name = project.file_name().map(|n| n.to_string_lossy().into_owned()).unwrap_or_default();
        let mut warning = None;
        // Two attempts: the second after removing a stale lock.
        for _ in 0..2 {
            match std::fs::OpenOptions::new().write(true).create_new(true).open(&path) {
                Ok(mut f) => {
                    f.write_all(text.as_bytes()).and_then(|_| f.sync_all()).map_err(|e| Error::io(&path, e))?;
                    return Ok(ReviewLock { path, info, warning });
                }
                Err(e) if e.kind() == std::io::ErrorKind::AlreadyExists => {
                    let held =
                        std::fs::read_to_string(&path).ok().and_then(|t| serde_json::from_str::<LockInfo>(&t).ok());
                    let Some(held) = held else {
                        return Err(Error::input(
                            project,
                            "review lock",
                            format!(
                                "{name} is locked by {} which cannot be read; if nobody is reviewing, delete it",
                                path.display()
                            ),
                        ));
                    };
                    if held.host != info.host || alive(held.pid) {
                        return Err(Error::input(
                            project,
                            "review lock",
                            format!(
                                "{name} is being reviewed by {} (pid {} on {} since {}); wait for them to finish, or if that session is gone, delete {}",
                                held.operator,
                                held.pid,
                                held.host,
                                held.time,
                                path.display()
                            ),
                        ));
                    }
                    warning = Some(format!(
                        "took over the stale review lock of {} (pid {} on {} since {} is gone); their committed edits are kept",
                        held.operator, held.pid, held.host, held.time
                    ));
                    std::fs::remove_file(&path).map_err(|e| Error::io(&path, e))?;
                }
                Err(e) => return Err(Error::io(&path, e)),
            }
        }
        Err(Error::input(
            project,
            "review lock",
            format!("could not take {} (another process keeps creating it)", path.display()),
        ))
    }

    pub fn info(&self) -> &LockInfo {
        &self.info
    }
}

impl Drop for ReviewLock {
    fn drop(&mut self) {
        // Only remove the file if it is still ours (not taken over by someone else meanwhile).
        let ours = std::fs::read_to_string(&self.path)
            .ok()
            .and_then(|t| serde_json::from_str::<LockInfo>(&t).ok())
            .is_some_and(|held| held == self.info);
        if ours {
            let _ = std::fs::remove_file(&self.path);
        }
    }
}
