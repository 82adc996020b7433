//! Telemetry logs in the `.tlog` format QGroundControl, MAVProxy and
//! MAVExplorer read: every frame preceded by a big-endian u64 timestamp in
//! microseconds since the Unix epoch.

use std::fs::File;
use std::io::{BufWriter, Read, Write};
use std::path::Path;
use std::time::{SystemTime, UNIX_EPOCH};

use super::frame::{RxCounters, for_each_raw};

/// Appends frames to a `.tlog` file. Each frame is written whole and the
/// buffer is flushed at least once a second, so a crash loses at most the
/// last second of log.
pub struct TlogWriter {
    out: BufWriter<File>,
    last_flush: std::time::Instant,
    pub frames: u64,
}

impl TlogWriter {
    pub fn create(path: &Path) -> std::io::Result<Self> {
        if let Some(dir) = path.parent()
            && !dir.as_os_str().is_empty()
        {
            std::fs::create_dir_all(dir)?;
        }
        Ok(TlogWriter {
            out: BufWriter::new(File::create(path)?),
            last_flush: std::time::Instant::now(),
            frames: 0,
        })
    }

    /// Microseconds since the Unix epoch, now.
    pub fn now_us() -> u64 {
        SystemTime::now()
            .duration_since(UNIX_EPOCH)
            .map(|d| d.as_micros() as u64)
            .unwrap_or(0)
    }

    pub fn write(&mut self, time_us: u64, frame: &[u8]) -> std::io::Result<()> {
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
