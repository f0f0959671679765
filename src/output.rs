//! What the commands write besides plots: markdown tables (for the terminal and the docs) and
//! JSON result files.

use std::fmt::{Display, Write};
use std::path::Path;

use serde::Serialize;
use tempo_core::write_atomic;

/// A column's alignment.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Align {
    /// Text.
    Left,
    /// Numbers.
    Right,
}

/// A markdown table, written row by row.
#[derive(Debug, Clone)]
pub struct Table {
    text: String,
    columns: usize,
}

impl Table {
    /// The header and its alignment row.
    pub fn new<S: AsRef<str>>(columns: &[(S, Align)]) -> Table {
        let mut text = String::from("|");
        for (name, _) in columns {
            let _ = write!(text, " {} |", name.as_ref());
        }
        text.push_str("\n|");
        for (_, align) in columns {
            text.push_str(match align {
                Align::Left => "---|",
                Align::Right => "---:|",
            });
        }
        text.push('\n');
        Table { text, columns: columns.len() }
    }

    /// Text columns named `left`, then number columns named `right`.
    pub fn left_right<L: AsRef<str>, R: AsRef<str>>(left: &[L], right: &[R]) -> Table {
        let columns: Vec<(&str, Align)> = left
            .iter()
            .map(|c| (c.as_ref(), Align::Left))
            .chain(right.iter().map(|c| (c.as_ref(), Align::Right)))
            .collect();
        Table::new(&columns)
    }

    /// One row; it must have as many cells as the header has columns.
    pub fn row<D: Display>(&mut self, cells: impl IntoIterator<Item = D>) -> &mut Table {
        let mut n = 0;
        self.text.push('|');
        for cell in cells {
            let _ = write!(self.text, " {cell} |");
            n += 1;
        }
        self.text.push('\n');
        debug_assert_eq!(n, self.columns, "a row of {n} cells in a table of {} columns", self.columns);
        self
    }

    /// The markdown.
    pub fn finish(self) -> String {
        self.text
    }
}

/// Writes `value` as pretty JSON to `path`, atomically.
pub fn write_json(path: &Path, value: &impl Serialize) -> tempo_core::Result<()> {
    let text =
        serde_json::to_string_pretty(value).map_err(|e| tempo_core::Error::backend("serde_json", e))?;
    write_atomic(path, text.as_bytes())
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_table_is_markdown_with_its_alignment_row() {
        let mut t = Table::left_right(&["task"], &["SR (%)", "calls"]);
        t.row(["reach".to_string(), format!("{:.1}", 66.0), "2.21".into()]);
        t.row(["push", "84.0", "2.81"]);
        assert_eq!(
            t.finish(),
            "| task | SR (%) | calls |\n|---|---:|---:|\n| reach | 66.0 | 2.21 |\n| push | 84.0 | 2.81 |\n"
        );
        let t = Table::new(&[("a", Align::Right), ("b", Align::Left)]);
        assert_eq!(t.finish(), "| a | b |\n|---:|---|\n");
    }

    #[test]
    fn json_is_written_pretty_and_atomically() {
        let dir = tempfile::tempdir().unwrap();
        let path = dir.path().join("r.json");
        write_json(&path, &serde_json::json!({"a": 1})).unwrap();
        assert_eq!(std::fs::read_to_string(&path).unwrap(), "{\n  \"a\": 1\n}");
    }
}
