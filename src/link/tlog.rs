//! Telemetry logs in the `.tlog` format QGroundControl, MAVProxy and
//! MAVExplorer read: every frame preceded by a big-endian u64 timestamp in
//! microseconds since the Unix epoch.

use std::fs::File;
use std::io::{BufWriter, Read, Write};
use std::path::Path;
use std::time::{SystemTime, UNIX_EPOCH};

use super::frame::{RxCounters, for_each_raw};

/// Largest `.tlog` part before the log moves on to the next, bytes.
pub const PART_BYTES: u64 = 64 << 20;
/// Parts kept of one log (the oldest are deleted): at most 1.25 GiB.
pub const KEEP_PARTS: usize = 20;

/// Appends frames to a `.tlog` file. Each frame is written whole and the
/// buffer is flushed at least once a second, so a crash loses at most the
/// last second of log. The log rotates: past [`PART_BYTES`] it continues in
/// `NAME.1.tlog`, `NAME.2.tlog`, … and keeps the newest [`KEEP_PARTS`].
/// Files are private (0600): they hold positions and, on signed links, the
/// signatures' timestamps.
pub struct TlogWriter {
    out: BufWriter<File>,
    last_flush: std::time::Instant,
    pub frames: u64,
    base: std::path::PathBuf,
    part: usize,
    bytes: u64,
    max_bytes: u64,
    keep: usize,
}

fn private_file(path: &Path) -> std::io::Result<File> {
    let mut o = std::fs::OpenOptions::new();
    o.write(true).create(true).truncate(true);
    #[cfg(unix)]
    {
        use std::os::unix::fs::OpenOptionsExt;
        o.mode(0o600);
    }
    o.open(path)
}

impl TlogWriter {
    pub fn create(path: &Path) -> std::io::Result<Self> {
        Self::rotating(path, PART_BYTES, KEEP_PARTS)
    }

    /// A log that moves to a new part past `max_bytes` and keeps `keep` parts.
    pub fn rotating(path: &Path, max_bytes: u64, keep: usize) -> std::io::Result<Self> {
        if let Some(dir) = path.parent()
            && !dir.as_os_str().is_empty()
        {
            std::fs::create_dir_all(dir)?;
        }
        Ok(TlogWriter {
            out: BufWriter::new(private_file(path)?),
            last_flush: std::time::Instant::now(),
            frames: 0,
            base: path.to_path_buf(),
            part: 0,
            bytes: 0,
            max_bytes: max_bytes.max(1024),
            keep: keep.max(1),
        })
    }

    /// The file of part `k` (0: the name given).
    pub fn part_path(&self, k: usize) -> std::path::PathBuf {
        if k == 0 {
            return self.base.clone();
        }
        let stem = self
            .base
            .file_stem()
            .map(|s| s.to_string_lossy().into_owned())
            .unwrap_or_default();
        self.base.with_file_name(format!("{stem}.{k}.tlog"))
    }

    fn rotate(&mut self) -> std::io::Result<()> {
        self.out.flush()?;
        self.part += 1;
        self.out = BufWriter::new(private_file(&self.part_path(self.part))?);
        self.bytes = 0;
        if self.part >= self.keep {
            let _ = std::fs::remove_file(self.part_path(self.part - self.keep));
        }
        Ok(())
    }

    /// Microseconds since the Unix epoch, now.
    pub fn now_us() -> u64 {
        SystemTime::now()
            .duration_since(UNIX_EPOCH)
            .map(|d| d.as_micros() as u64)
            .unwrap_or(0)
    }

    pub fn write(&mut self, time_us: u64, frame: &[u8]) -> std::io::Result<()> {
        if self.bytes + 8 + frame.len() as u64 > self.max_bytes && self.bytes > 0 {
            self.rotate()?;
        }
        self.bytes += 8 + frame.len() as u64;
        self.out.write_all(&time_us.to_be_bytes())?;
        self.out.write_all(frame)?;
        self.frames += 1;
        if self.last_flush.elapsed().as_secs_f64() >= 1.0 {
            self.flush()?;
        }
        Ok(())
    }

    pub fn flush(&mut self) -> std::io::Result<()> {
        self.last_flush = std::time::Instant::now();
        self.out.flush()
    }
}

impl Drop for TlogWriter {
    fn drop(&mut self) {
        let _ = self.out.flush();
    }
}

/// Reads a `.tlog` back as (timestamp µs, frame bytes).
pub fn read_tlog(path: &Path) -> std::io::Result<Vec<(u64, Vec<u8>)>> {
    let mut buf = Vec::new();
    File::open(path)?.read_to_end(&mut buf)?;
    let mut out = Vec::new();
    let mut i = 0;
    while i + 8 < buf.len() {
        let ts = u64::from_be_bytes(buf[i..i + 8].try_into().unwrap_or([0; 8]));
        let mut c = RxCounters::default();
        let mut len = None;
        // the frame right after the timestamp (a frame is at most 280 bytes)
        let window = &buf[i + 8..(i + 8 + 280).min(buf.len())];
        for_each_raw(window, &mut c, |raw| {
            if len.is_none() && raw.bytes.as_ptr() == window.as_ptr() {
                len = Some(raw.bytes.len());
            }
        });
        let Some(len) = len else {
            return Err(std::io::Error::new(
                std::io::ErrorKind::InvalidData,
                format!("no valid frame after the timestamp at byte {i}"),
            ));
        };
        out.push((ts, buf[i + 8..i + 8 + len].to_vec()));
        i += 8 + len;
    }
    Ok(out)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn rotates_keeps_the_newest_parts_and_is_private() {
        let dir = tempfile::tempdir().unwrap();
        let path = dir.path().join("run.tlog");
        let frame = [0xFDu8; 100];
        let mut w = TlogWriter::rotating(&path, 2048, 3).unwrap();
        for k in 0..200u64 {
            w.write(k, &frame).unwrap();
        }
        w.flush().unwrap();
        let mut names: Vec<String> = std::fs::read_dir(dir.path())
            .unwrap()
            .map(|e| e.unwrap().file_name().to_string_lossy().into_owned())
            .collect();
        names.sort();
        // 108 bytes a frame, 18 frames a part: 12 parts written, 3 kept
        assert_eq!(names.len(), 3, "{names:?}");
        assert!(names.contains(&"run.11.tlog".to_string()), "{names:?}");
        let total: u64 = names
            .iter()
            .map(|n| std::fs::metadata(dir.path().join(n)).unwrap().len())
            .sum();
        assert!(total <= 3 * 2048, "{total}");
        #[cfg(unix)]
        {
            use std::os::unix::fs::PermissionsExt;
            for n in &names {
                let m = std::fs::metadata(dir.path().join(n))
                    .unwrap()
                    .permissions()
                    .mode();
                assert_eq!(m & 0o777, 0o600, "{n}");
            }
        }
    }
}
