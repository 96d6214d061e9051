//! The first difference between a recorded trace and a fresh one, for test failures that
//! say where and what changed.

use core::fmt;

/// The first line at which two texts differ.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct Mismatch {
    /// Line number, from 1.
    pub line: usize,
    /// The recorded line (`None`: the recording ended before).
    pub recorded: Option<String>,
    /// The produced line (`None`: the fresh output ended before).
    pub produced: Option<String>,
    /// Lines in the recorded text.
    pub recorded_lines: usize,
    /// Lines in the produced text.
    pub produced_lines: usize,
}

impl fmt::Display for Mismatch {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        let show = |l: &Option<String>| l.clone().unwrap_or_else(|| "<end of text>".into());
        writeln!(
            f,
            "first difference at line {} (recorded {} lines, produced {}):",
            self.line, self.recorded_lines, self.produced_lines
        )?;
        writeln!(f, "  recorded: {}", show(&self.recorded))?;
        write!(f, "  produced: {}", show(&self.produced))
    }
}

/// The first line where `recorded` and `produced` differ, `None` when they are equal.
pub fn first_mismatch(recorded: &str, produced: &str) -> Option<Mismatch> {
    if recorded == produced {
        return None;
    }
    let mut a = recorded.lines();
    let mut b = produced.lines();
    let mut line = 0;
    loop {
        line += 1;
        match (a.next(), b.next()) {
            (Some(x), Some(y)) if x == y => continue,
            (None, None) => {
                // Same lines, different line endings or final newline.
                return Some(Mismatch {
                    line,
                    recorded: Some(format!(
                        "{:?}",
                        recorded.get(recorded.len().saturating_sub(2)..)
                    )),
                    produced: Some(format!(
                        "{:?}",
                        produced.get(produced.len().saturating_sub(2)..)
                    )),
                    recorded_lines: recorded.lines().count(),
                    produced_lines: produced.lines().count(),
                });
            }
            (x, y) => {
                return Some(Mismatch {
                    line,
                    recorded: x.map(str::to_owned),
                    produced: y.map(str::to_owned),
                    recorded_lines: recorded.lines().count(),
                    produced_lines: produced.lines().count(),
                })
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn equal_texts_have_no_mismatch() {
        assert_eq!(first_mismatch("a\nb\n", "a\nb\n"), None);
    }

    #[test]
    fn the_first_differing_line_is_named() {
        let m = first_mismatch("a\nb\nc\n", "a\nB\nc\n").unwrap();
        assert_eq!(m.line, 2);
        assert_eq!(m.recorded.as_deref(), Some("b"));
        assert_eq!(m.produced.as_deref(), Some("B"));
        let m = first_mismatch("a\nb\n", "a\n").unwrap();
        assert_eq!(
            (m.line, m.produced, m.recorded_lines, m.produced_lines),
            (2, None, 2, 1)
        );
        assert!(first_mismatch("a\nb\n", "a\nb")
            .unwrap()
            .to_string()
            .contains("line 3"));
    }
}
