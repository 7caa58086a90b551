//! Markdown for the reports: tables with a header row and one row per
//! record, as GitHub and most viewers render them.

/// A Markdown table being written.
pub struct Table {
    text: String,
    columns: usize,
}

impl Table {
    /// A table with these column headers.
    pub fn new(header: &[&str]) -> Table {
        let mut text = format!("| {} |\n|", header.join(" | "));
        text.push_str(&"---|".repeat(header.len()));
        text.push('\n');
        Table {
            text,
            columns: header.len(),
        }
    }

    /// Appends a row; it has one cell per column.
    pub fn row(&mut self, cells: &[String]) {
        assert_eq!(cells.len(), self.columns, "a row of {cells:?}");
        self.text.push_str(&format!("| {} |\n", cells.join(" | ")));
    }

    /// The table's text, ending in a newline.
    pub fn finish(self) -> String {
        self.text
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_table_has_a_rule_under_its_header_and_a_line_per_row() {
        let mut t = Table::new(&["lattice", "RMSE"]);
        t.row(&["cc".into(), "0.12".into()]);
        t.row(&["bcc".into(), String::new()]);
        assert_eq!(
            t.finish(),
            "| lattice | RMSE |\n|---|---|\n| cc | 0.12 |\n| bcc |  |\n"
        );
    }
}
