//! Files and folders that are either complete or absent: written beside their destination, flushed to
//! disk (fsync) and renamed over it, so a crash, a full disk or Ctrl-C mid-write never leaves a
//! truncated checkpoint, a half-written metrics file or a dataset cache mixing two imports.

use std::fs::File;
use std::io::Write;
use std::path::{Path, PathBuf};

/// A sibling path for work in progress: `.NAME.TAG-PID` in the same folder (same file system, so the
/// final rename is atomic).
pub fn sibling(path: &Path, tag: &str) -> PathBuf {
    let name = path.file_name().map_or_else(|| "out".into(), |n| n.to_string_lossy().to_string());
    path.with_file_name(format!(".{name}.{tag}-{}", std::process::id()))
}

fn sync_parent(path: &Path) -> std::io::Result<()> {
    match path.parent().filter(|d| !d.as_os_str().is_empty()) {
        Some(dir) => File::open(dir)?.sync_all(),
        None => Ok(()),
    }
}

/// Flushes the finished file `tmp` to disk and renames it to `path`.
pub fn persist(tmp: &Path, path: &Path) -> std::io::Result<()> {
    File::open(tmp)?.sync_all()?;
    std::fs::rename(tmp, path)?;
    sync_parent(path)
}

/// Writes `bytes` to `path` atomically.
pub fn write(path: &Path, bytes: impl AsRef<[u8]>) -> std::io::Result<()> {
    let tmp = sibling(path, "partial");
    let mut f = File::create(&tmp)?;
    f.write_all(bytes.as_ref())?;
    drop(f);
    persist(&tmp, path)
}

/// Builds a folder with `build` (given a fresh sibling folder) and, only if it succeeds, puts it in
/// place of `path`, replacing what was there. On failure the old folder is untouched and the partial
/// one removed. `io_err` turns a file-system failure of the swap itself into the caller's error.
pub fn replace_dir<T, E>(path: &Path, build: impl FnOnce(&Path) -> Result<T, E>, io_err: impl Fn(std::io::Error) -> E) -> Result<T, E> {
    let fresh = sibling(path, "building");
    if fresh.exists() {
        std::fs::remove_dir_all(&fresh).map_err(&io_err)?;
    }
    std::fs::create_dir_all(&fresh).map_err(&io_err)?;
    let out = match build(&fresh) {
        Ok(out) => out,
        Err(e) => {
            let _ = std::fs::remove_dir_all(&fresh);
            return Err(e);
        }
    };
    let swap = || -> std::io::Result<()> {
        let old = sibling(path, "replaced");
        if path.exists() {
            std::fs::rename(path, &old)?;
        }
        std::fs::rename(&fresh, path)?;
        sync_parent(path)?;
        if old.exists() {
            std::fs::remove_dir_all(&old)?;
        }
        Ok(())
    };
    swap().map_err(io_err)?;
    Ok(out)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_failed_build_leaves_the_old_folder_and_a_good_one_replaces_it() {
        let root = tempfile::tempdir().unwrap();
        let out = root.path().join("cache");
        std::fs::create_dir_all(&out).unwrap();
        std::fs::write(out.join("old.txt"), "old").unwrap();
        let failed: Result<(), std::io::Error> = replace_dir(
            &out,
            |dir| {
                std::fs::write(dir.join("new.txt"), "half")?;
                Err(std::io::Error::other("bag 3 is truncated"))
            },
            |e| e,
        );
        assert!(failed.is_err());
        assert_eq!(std::fs::read_to_string(out.join("old.txt")).unwrap(), "old");
        assert!(!out.join("new.txt").exists());
        assert_eq!(std::fs::read_dir(root.path()).unwrap().count(), 1, "no partial folder left");
        replace_dir(&out, |dir| std::fs::write(dir.join("new.txt"), "new"), |e| e).unwrap();
        assert!(!out.join("old.txt").exists() && out.join("new.txt").exists());
        assert_eq!(std::fs::read_dir(root.path()).unwrap().count(), 1);
        write(&out.join("f.json"), "{}").unwrap();
        assert_eq!(std::fs::read_to_string(out.join("f.json")).unwrap(), "{}");
    }
}
