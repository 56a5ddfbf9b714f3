//! File output that never leaves a half-written file: write a temporary
//! sibling, then rename it over the target.

use std::io::Write;
use std::path::Path;

use crate::error::{Error, Result};

pub fn write_atomic(path: &Path, bytes: &[u8]) -> Result<()> {
    if let Some(dir) = path.parent().filter(|d| !d.as_os_str().is_empty()) {
        std::fs::create_dir_all(dir).map_err(|e| Error::io(dir, e))?;
    }
    let name = path
        .file_name()
        .map(|n| n.to_string_lossy().into_owned())
        .unwrap_or_default();
    let tmp = path.with_file_name(format!(".{name}.tmp-{}", std::process::id()));
    let written = std::fs::File::create(&tmp)
        .and_then(|mut f| f.write_all(bytes).and_then(|_| f.sync_all()))
        .and_then(|_| std::fs::rename(&tmp, path));
    if let Err(e) = written {
        let _ = std::fs::remove_file(&tmp);
        return Err(Error::io(path, e));
    }
    Ok(())
}

/// An output folder, checked and made before any work: a file in its place
/// is refused now, not after a long run whose results would be lost.
pub fn prepare_out_dir(path: &Path) -> Result<()> {
    // A link to a folder that is gone: create_dir_all would only say
    // "File exists", which names neither the link nor what it points to.
    if let (Ok(link), Err(_)) = (std::fs::read_link(path), path.metadata()) {
        return Err(Error::invalid(
            "--out",
            format!(
                "{} is a link to {}, which does not exist: make that folder, or remove the link",
                path.display(),
                link.display()
            ),
        ));
    }
    if path.exists() && !path.is_dir() {
        return Err(Error::invalid(
            "--out",
            format!("{} exists and is not a folder", path.display()),
        ));
    }
    std::fs::create_dir_all(path).map_err(|e| Error::io(path, e))
}

/// An output file, checked before any work: a folder in its place is
/// refused and the folder it goes in is made.
pub fn prepare_out_file(path: &Path) -> Result<()> {
    if path.is_dir() {
        return Err(Error::invalid(
            "output file",
            format!("{} is a folder", path.display()),
        ));
    }
    match path.parent().filter(|d| !d.as_os_str().is_empty()) {
        Some(dir) => prepare_out_dir(dir),
        None => Ok(()),
    }
}

/// A run directory held by one process: an OS lock (flock) on `DIR/.lock`,
/// which records the holder's pid. A second run on the same directory is
/// refused instead of interleaving its logs and checkpoints with the
/// first's; the lock dies with its process, so a killed run never blocks
/// the next one. The file stays (deleting it would let a third run lock a
/// fresh file while a second still holds the old one).
pub struct RunLock {
    _file: std::fs::File,
}

impl RunLock {
    pub fn acquire(dir: &Path) -> Result<RunLock> {
        prepare_out_dir(dir)?;
        let path = dir.join(".lock");
        let mut file = std::fs::OpenOptions::new()
            .read(true)
            .write(true)
            .create(true)
            .truncate(false)
            .open(&path)
            .map_err(|e| Error::io(&path, e))?;
        match file.try_lock() {
            Ok(()) => {}
            Err(std::fs::TryLockError::WouldBlock) => {
                let holder = std::fs::read_to_string(&path).unwrap_or_default();
                return Err(Error::invalid(
                    "run directory",
                    format!(
                        "{} is in use by a running process ({}, holding {})",
                        dir.display(),
                        match holder.trim() {
                            "" => "pid unknown".to_string(),
                            pid => format!("pid {pid}"),
                        },
                        path.display()
                    ),
                ));
            }
            Err(std::fs::TryLockError::Error(e)) => return Err(Error::io(&path, e)),
        }
        let recorded = file
            .set_len(0)
            .and_then(|_| writeln!(file, "{}", std::process::id()));
        recorded.map_err(|e| Error::io(&path, e))?;
        Ok(RunLock { _file: file })
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_run_directory_is_held_by_one_run_at_a_time() {
        let dir = std::env::temp_dir().join(format!("avoid-lock-{}", std::process::id()));
        let first = RunLock::acquire(&dir).unwrap();
        let err = RunLock::acquire(&dir).err().expect("refused while held");
        let pid = std::process::id().to_string();
        assert!(
            err.to_string().contains(".lock") && err.to_string().contains(&pid),
            "{err}"
        );
        drop(first);
        let again = RunLock::acquire(&dir).unwrap();
        drop(again);
        // What a killed run leaves: the file with a dead pid, but no lock.
        std::fs::write(dir.join(".lock"), "4194999\n").unwrap();
        let after_a_crash = RunLock::acquire(&dir).expect("a stale .lock does not block");
        assert_eq!(
            std::fs::read_to_string(dir.join(".lock")).unwrap().trim(),
            pid
        );
        drop(after_a_crash);
        std::fs::remove_dir_all(&dir).unwrap();
    }

    #[test]
    fn outputs_are_checked_before_the_work() {
        let dir = std::env::temp_dir().join(format!("avoid-out-{}", std::process::id()));
        prepare_out_dir(&dir.join("a/b")).unwrap();
        assert!(dir.join("a/b").is_dir());
        std::fs::write(dir.join("file"), "x").unwrap();
        let err = prepare_out_dir(&dir.join("file")).unwrap_err();
        assert!(err.to_string().contains("not a folder"), "{err}");
        let err = prepare_out_file(&dir.join("a")).unwrap_err();
        assert!(err.to_string().contains("is a folder"), "{err}");
        prepare_out_file(&dir.join("c/out.json")).unwrap();
        assert!(dir.join("c").is_dir() && !dir.join("c/out.json").exists());
        assert!(prepare_out_file(&dir.join("file/out.json")).is_err());
        // A link whose folder is gone: named, with where it points.
        #[cfg(unix)]
        {
            std::os::unix::fs::symlink(dir.join("gone"), dir.join("link")).unwrap();
            let err = prepare_out_dir(&dir.join("link")).unwrap_err();
            assert!(
                err.to_string().contains("gone") && err.to_string().contains("does not exist"),
                "{err}"
            );
            assert!(RunLock::acquire(&dir.join("link")).is_err());
            std::fs::create_dir(dir.join("gone")).unwrap();
            prepare_out_dir(&dir.join("link")).expect("a link to a folder is a folder");
        }
        std::fs::remove_dir_all(&dir).unwrap();
    }

    #[test]
    fn writes_whole_files_and_reports_bad_paths() {
        let dir = std::env::temp_dir().join(format!("avoid-fsutil-{}", std::process::id()));
        let path = dir.join("sub/out.json");
        write_atomic(&path, b"{}").unwrap();
        assert_eq!(std::fs::read(&path).unwrap(), b"{}");
        write_atomic(&path, b"[1]").unwrap();
        assert_eq!(std::fs::read(&path).unwrap(), b"[1]");
        // A directory where the file should go: an error naming the path, no temp file left.
        let err = write_atomic(&dir.join("sub"), b"x").unwrap_err();
        assert!(err.to_string().contains("sub"), "{err}");
        let leftovers: Vec<_> = std::fs::read_dir(&dir)
            .unwrap()
            .flatten()
            .filter(|e| e.file_name().to_string_lossy().contains(".tmp-"))
            .collect();
        assert!(leftovers.is_empty());
        std::fs::remove_dir_all(&dir).unwrap();
    }
}
