//! The run folder: one per training run, by default a new folder under
//! `checkpoints/` named after the experiment and the start time (UTC). Every
//! file is written to a temporary name and renamed into place, so a crash
//! never leaves a half-written file under the final name. A folder that
//! holds a run is never written into by another run: it is continued with
//! `--resume`, or replaced whole with `--force`.

use std::fs;
use std::io::Write;
use std::path::{Path, PathBuf};
use std::time::{SystemTime, UNIX_EPOCH};

use crate::foundation::error::{Error, Result};

/// Default parent of run folders.
pub const CHECKPOINTS: &str = "checkpoints";

/// A run folder on disk.
#[derive(Debug, Clone)]
pub struct RunDir {
    path: PathBuf,
}

impl RunDir {
    /// Refuse `out` where a new run would mix with what it holds: a run
    /// (continued with `--resume`, or replaced with `force`) or files that
    /// are not a run (never replaced). Checked before anything is built.
    pub fn check_fresh(out: Option<&Path>, force: bool) -> Result<()> {
        let Some(out) = out else { return Ok(()) };
        match Holds::of(out)? {
            Holds::Nothing => Ok(()),
            Holds::Run if force => Ok(()),
            Holds::Run => Err(Error::input(format!(
                "--out {0}: the folder holds a run already; continue it with `--resume {0}`, name a new folder, or pass --force to start it afresh (its files are deleted)",
                out.display()
            ))),
            Holds::Other => Err(Error::input(format!(
                "--out {}: the folder holds files that are not a tpi run (no experiment.toml); name a new or empty folder",
                out.display()
            ))),
        }
    }

    /// Create `out`, or a fresh `checkpoints/<name>-<YYYYMMDD-HHMMSS>`
    /// folder. A run already in `out` (allowed by [`RunDir::check_fresh`]
    /// with `force`) is swapped for an empty folder in one rename, then
    /// deleted: `out` is never seen holding both.
    pub fn create(out: Option<&Path>, name: &str, force: bool) -> Result<Self> {
        Self::check_fresh(out, force)?;
        let path = match out {
            Some(out) => out.to_path_buf(),
            None => unique(
                Path::new(CHECKPOINTS),
                &format!("{name}-{}", utc_stamp(SystemTime::now())),
            ),
        };
        if Holds::of(&path)? == Holds::Run {
            replace_with_empty(&path)?;
        }
        fs::create_dir_all(&path)
            .map_err(|e| Error::io(&path, format!("cannot create run folder: {e}")))?;
        Ok(Self { path })
    }

    /// Refuse `path` as a resumed run's folder where it is not the
    /// checkpoint's own `home` and [`RunDir::check_fresh`] refuses it.
    pub fn check_continued(path: &Path, home: &Path, force: bool) -> Result<()> {
        match same_folder(path, home) {
            true => Ok(()),
            false => Self::check_fresh(Some(path), force),
        }
    }

    /// The run folder `path` of a resumed run: the checkpoint's own `home`,
    /// or a new one (as [`RunDir::create`]).
    pub fn continued(path: &Path, home: &Path, force: bool) -> Result<Self> {
        match same_folder(path, home) {
            true => Ok(Self {
                path: path.to_path_buf(),
            }),
            false => Self::create(Some(path), "", force),
        }
    }

    /// The folder.
    pub fn path(&self) -> &Path {
        &self.path
    }

    /// A file inside the folder.
    pub fn file(&self, name: &str) -> PathBuf {
        self.path.join(name)
    }

    /// Write a whole file atomically: temporary name, fsync, rename.
    pub fn write(&self, name: &str, contents: &[u8]) -> Result<()> {
        write_atomic(&self.file(name), contents)
    }
}

/// Read a JSON file a run or a sweep wrote (a summary, a point record).
pub fn read_json<T: serde::de::DeserializeOwned>(path: &Path) -> Result<T> {
    let text = fs::read_to_string(path).map_err(|e| Error::io(path, e))?;
    serde_json::from_str(&text).map_err(|e| Error::input(format!("{}: {e}", path.display())))
}

/// Write `path` via a temporary sibling and a rename, so readers see the old
/// file or the new one, never a torn one.
pub fn write_atomic(path: &Path, contents: &[u8]) -> Result<()> {
    let tmp = path.with_extension(format!(
        "{}.tmp",
        path.extension().and_then(|e| e.to_str()).unwrap_or("")
    ));
    let result = (|| {
        let mut file = fs::File::create(&tmp)?;
        file.write_all(contents)?;
        file.sync_all()?;
        fs::rename(&tmp, path)
    })();
    result.map_err(|e| {
        let _ = fs::remove_file(&tmp);
        Error::io(path, e)
    })
}

fn same_folder(a: &Path, b: &Path) -> bool {
    match (a.canonicalize(), b.canonicalize()) {
        (Ok(a), Ok(b)) => a == b,
        _ => false,
    }
}

/// What a folder named by `--out` holds.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
enum Holds {
    /// Nothing (or it does not exist).
    Nothing,
    /// A run: its `experiment.toml`.
    Run,
    /// Files that are not a run's.
    Other,
}

impl Holds {
    fn of(path: &Path) -> Result<Self> {
        if !path.exists() {
            return Ok(Self::Nothing);
        }
        if !path.is_dir() {
            return Err(Error::input(format!(
                "--out {}: a file, not a folder; name a folder for the run",
                path.display()
            )));
        }
        if path.join("experiment.toml").is_file() {
            return Ok(Self::Run);
        }
        let mut entries = fs::read_dir(path).map_err(|e| Error::io(path, e))?;
        Ok(match entries.next() {
            None => Self::Nothing,
            Some(_) => Self::Other,
        })
    }
}

/// Put an empty folder where the run folder `path` is, in one atomic
/// exchange (Linux's `renameat2`; two renames where the file system has no
/// exchange), then delete the old run.
fn replace_with_empty(path: &Path) -> Result<()> {
    let name = path
        .file_name()
        .map_or_else(|| "run".into(), |n| n.to_string_lossy().into_owned());
    let aside = path.with_file_name(format!(".{name}.replaced-{}", std::process::id()));
    fs::create_dir(&aside).map_err(|e| Error::io(&aside, e))?;
    if !exchange(&aside, path) {
        fs::remove_dir(&aside).map_err(|e| Error::io(&aside, e))?;
        fs::rename(path, &aside).map_err(|e| Error::io(path, e))?;
        fs::create_dir(path).map_err(|e| Error::io(path, e))?;
    }
    fs::remove_dir_all(&aside).map_err(|e| Error::io(&aside, e))
}

/// Swap `a` and `b` atomically; `false` where the system cannot.
#[cfg(target_os = "linux")]
fn exchange(a: &Path, b: &Path) -> bool {
    use std::ffi::CString;
    use std::os::unix::ffi::OsStrExt;
    let (Ok(a), Ok(b)) = (
        CString::new(a.as_os_str().as_bytes()),
        CString::new(b.as_os_str().as_bytes()),
    ) else {
        return false;
    };
    // SAFETY: both are NUL-terminated paths that outlive the call.
    let rc = unsafe {
        libc::renameat2(
            libc::AT_FDCWD,
            a.as_ptr(),
            libc::AT_FDCWD,
            b.as_ptr(),
            libc::RENAME_EXCHANGE,
        )
    };
    rc == 0
}

#[cfg(not(target_os = "linux"))]
fn exchange(_: &Path, _: &Path) -> bool {
    false
}

/// `parent/stem`, or `parent/stem-2`, `-3`, ... if that exists already.
fn unique(parent: &Path, stem: &str) -> PathBuf {
    let first = parent.join(stem);
    if !first.exists() {
        return first;
    }
    (2..)
        .map(|i| parent.join(format!("{stem}-{i}")))
        .find(|p| !p.exists())
        .expect("an unused name exists")
}

/// `YYYYMMDD-HHMMSS` in UTC.
fn utc_stamp(time: SystemTime) -> String {
    let secs = time.duration_since(UNIX_EPOCH).map_or(0, |d| d.as_secs());
    let (days, rem) = (secs / 86_400, secs % 86_400);
    let (y, m, d) = civil_from_days(days as i64);
    format!(
        "{y:04}{m:02}{d:02}-{:02}{:02}{:02}",
        rem / 3600,
        rem % 3600 / 60,
        rem % 60
    )
}

/// Proleptic Gregorian date of a day count since 1970-01-01 (H. Hinnant's algorithm).
fn civil_from_days(z: i64) -> (i64, u32, u32) {
    let z = z + 719_468;
    let era = z.div_euclid(146_097);
    let doe = z.rem_euclid(146_097);
    let yoe = (doe - doe / 1460 + doe / 36_524 - doe / 146_096) / 365;
    let doy = doe - (365 * yoe + yoe / 4 - yoe / 100);
    let mp = (5 * doy + 2) / 153;
    let d = (doy - (153 * mp + 2) / 5 + 1) as u32;
    let m = if mp < 10 { mp + 3 } else { mp - 9 } as u32;
    (yoe + era * 400 + i64::from(m <= 2), m, d)
}

#[cfg(test)]
mod tests {
    use super::*;
    use std::time::Duration;

    #[test]
    fn stamps_known_dates() {
        assert_eq!(utc_stamp(UNIX_EPOCH), "19700101-000000");
        // 2026-12-12 07:25:15 UTC
        assert_eq!(
            utc_stamp(UNIX_EPOCH + Duration::from_secs(1_797_060_315)),
            "20261212-072515"
        );
        // 2000-02-29 (leap day) 23:59:59
        assert_eq!(
            utc_stamp(UNIX_EPOCH + Duration::from_secs(951_868_799)),
            "20000229-235959"
        );
    }
}
