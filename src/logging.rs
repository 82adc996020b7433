//! Logging: `RUST_LOG` filters (as every tracing program; `USV_GCS_LOG` is
//! read when it is unset, the name earlier versions used), `info` by
//! default. Text with colour only on a terminal (and never with
//! `NO_COLOR`), or one JSON object per line for log collectors.

use std::io::{IsTerminal, Write};

use tracing_subscriber::EnvFilter;
use tracing_subscriber::fmt::MakeWriter;

/// How log lines are written.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, clap::ValueEnum)]
pub enum LogFormat {
    /// Human-readable lines.
    #[default]
    Text,
    /// One JSON object per line (with the span fields: mission, request).
    Json,
}

/// The filter: `RUST_LOG`, else `USV_GCS_LOG`, else `info`. A filter that
/// does not parse is reported on stderr and `info` is used.
pub fn filter() -> EnvFilter {
    for var in ["RUST_LOG", "USV_GCS_LOG"] {
        match std::env::var(var) {
            Ok(v) if !v.trim().is_empty() => match EnvFilter::try_new(&v) {
                Ok(f) => return f,
                Err(e) => eprintln!("{var}={v:?}: {e}; logging at info"),
            },
            _ => {}
        }
    }
    EnvFilter::new("info")
}

/// Installs the global subscriber (once; later calls do nothing).
pub fn init(format: LogFormat) {
    let colour = std::io::stderr().is_terminal() && std::env::var_os("NO_COLOR").is_none();
    let builder = tracing_subscriber::fmt().with_env_filter(filter());
    let _ = match format {
        LogFormat::Text => builder
            .with_writer(Clean { ansi: colour })
            .with_ansi(colour)
            .try_init(),
        LogFormat::Json => builder
            .with_writer(std::io::stderr)
            .json()
            .with_current_span(true)
            .with_span_list(false)
            .try_init(),
    };
}

/// Text logs' writer: every line as one line. Outside strings (a mission's
/// name, an address, a boat's STATUSTEXT) reach the log inside fields; a
/// CR, LF, NUL or ESC in one would forge a line or recolour the terminal,
/// a bidirectional override would disguise what follows. Each event is
/// written as one buffer ending in a newline: what is not printable in it
/// is escaped (`\r`, `\u{1b}`), its own colours kept on a terminal.
struct Clean {
    ansi: bool,
}

impl<'a> MakeWriter<'a> for Clean {
    type Writer = CleanLine;

    fn make_writer(&'a self) -> CleanLine {
        CleanLine { ansi: self.ansi }
    }
}

struct CleanLine {
    ansi: bool,
}

impl Write for CleanLine {
    fn write(&mut self, buf: &[u8]) -> std::io::Result<usize> {
        std::io::stderr().write_all(clean_line(buf, self.ansi).as_bytes())?;
        Ok(buf.len())
    }

    fn flush(&mut self) -> std::io::Result<()> {
        std::io::stderr().flush()
    }
}

/// One formatted event made one printable line (see [`Clean`]).
pub fn clean_line(buf: &[u8], ansi: bool) -> String {
    let text = String::from_utf8_lossy(buf);
    let (body, newline) = match text.strip_suffix('\n') {
        Some(b) => (b, true),
        None => (&*text, false),
    };
    let mut out = String::with_capacity(body.len() + 1);
    for c in body.chars() {
        match c {
            '\t' => out.push(c),
            '\u{1b}' if ansi => out.push(c),
            c if c.is_control() || is_bidi_control(c) => out.extend(c.escape_default()),
            c => out.push(c),
        }
    }
    if newline {
        out.push('\n');
    }
    out
}

/// Unicode's bidirectional embeddings, overrides and isolates.
pub fn is_bidi_control(c: char) -> bool {
    matches!(c, '\u{202a}'..='\u{202e}' | '\u{2066}'..='\u{2069}')
}

#[cfg(test)]
mod tests {
    use super::*;

    /// Issue 32: a mission named with ESC, CR and LF reached the text log
    /// raw: a red word, then a forged line `FAKE LOG LINE level=ERROR`.
    #[test]
    fn an_outside_string_cannot_forge_a_log_line() {
        let line = "INFO mission created name=\u{1b}[31mRED\u{1b}[0m\r\nFAKE LOG LINE level=ERROR\u{0}\u{202e}x\n";
        let clean = clean_line(line.as_bytes(), false);
        assert_eq!(clean.matches('\n').count(), 1, "{clean:?}");
        assert!(clean.ends_with('\n'));
        for raw in ['\r', '\u{1b}', '\u{0}', '\u{202e}'] {
            assert!(!clean.contains(raw), "{raw:?} in {clean:?}");
        }
        assert!(clean.contains("\\r\\nFAKE LOG LINE"), "{clean:?}");
        // a terminal keeps the formatter's colours; the lines stay one
        let tty = clean_line(line.as_bytes(), true);
        assert!(tty.contains('\u{1b}') && tty.matches('\n').count() == 1);
    }
}
