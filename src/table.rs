//! A typed column table, written as CSV and, with the `parquet` feature, as
//! Parquet (docs/measurement.md, "Tables").
//!
//! Every tabular output (a run's stops, profiles and ρ(t); the calibration's
//! constants; the validation's checks) is built once as a [`Table`], so its
//! CSV and its Parquet hold the same values by construction. Invariants: all
//! columns have the same length; a float is written to CSV in Rust's `{:e}`,
//! the shortest form that reads back to the same bits, so the CSV and the
//! Parquet agree bit for bit; a missing integer or text is an empty CSV field
//! and a Parquet null.

/// The cells of one column.
#[derive(Debug, Clone, PartialEq)]
pub enum Cells {
    /// Integers; `None` is missing.
    Int(Vec<Option<i64>>),
    /// Floats (NaN allowed, written `NaN`).
    Float(Vec<f64>),
    /// Booleans (`true` / `false`).
    Bool(Vec<bool>),
    /// Text; `None` is missing.
    Text(Vec<Option<String>>),
}

impl Cells {
    fn len(&self) -> usize {
        match self {
            Cells::Int(v) => v.len(),
            Cells::Float(v) => v.len(),
            Cells::Bool(v) => v.len(),
            Cells::Text(v) => v.len(),
        }
    }

    fn csv_field(&self, row: usize, out: &mut String) {
        match self {
            Cells::Int(v) => {
                if let Some(x) = v[row] {
                    out.push_str(&x.to_string());
                }
            }
            Cells::Float(v) => out.push_str(&format!("{:e}", v[row])),
            Cells::Bool(v) => out.push_str(if v[row] { "true" } else { "false" }),
            Cells::Text(v) => {
                if let Some(s) = &v[row] {
                    out.push_str(&csv_quoted(s));
                }
            }
        }
    }
}

/// RFC 4180 quoting, only where a field needs it.
fn csv_quoted(s: &str) -> String {
    if s.contains([',', '"', '\n', '\r']) {
        format!("\"{}\"", s.replace('"', "\"\""))
    } else {
        s.to_string()
    }
}

/// Named columns of equal length.
#[derive(Debug, Clone, Default, PartialEq)]
pub struct Table {
    columns: Vec<(String, Cells)>,
}

impl Table {
    /// Append a column. Panics if its length differs from the table's: the
    /// builders of this crate make every column from the same rows.
    pub fn push(&mut self, name: &str, cells: Cells) -> &mut Self {
        if let Some((first, c)) = self.columns.first() {
            assert_eq!(
                c.len(),
                cells.len(),
                "column {name} has {} rows, {first} has {}",
                cells.len(),
                c.len()
            );
        }
        self.columns.push((name.to_string(), cells));
        self
    }

    /// Append an integer column.
    pub fn ints(&mut self, name: &str, v: impl IntoIterator<Item = Option<i64>>) -> &mut Self {
        self.push(name, Cells::Int(v.into_iter().collect()))
    }

    /// Append a float column.
    pub fn floats(&mut self, name: &str, v: impl IntoIterator<Item = f64>) -> &mut Self {
        self.push(name, Cells::Float(v.into_iter().collect()))
    }

    /// Append a boolean column.
    pub fn bools(&mut self, name: &str, v: impl IntoIterator<Item = bool>) -> &mut Self {
        self.push(name, Cells::Bool(v.into_iter().collect()))
    }

    /// Append a text column.
    pub fn texts(&mut self, name: &str, v: impl IntoIterator<Item = Option<String>>) -> &mut Self {
        self.push(name, Cells::Text(v.into_iter().collect()))
    }

    /// The column names in order.
    pub fn names(&self) -> Vec<&str> {
        self.columns.iter().map(|(n, _)| n.as_str()).collect()
    }

    /// A column by name.
    pub fn column(&self, name: &str) -> Option<&Cells> {
        self.columns.iter().find(|(n, _)| n == name).map(|(_, c)| c)
    }

    /// Rows (0 for a table without columns).
    pub fn rows(&self) -> usize {
        self.columns.first().map_or(0, |(_, c)| c.len())
    }

    /// The table as CSV: a header line of the names, then one line per row.
    pub fn csv(&self) -> String {
        let mut s = self.names().join(",");
        s.push('\n');
        for row in 0..self.rows() {
            for (k, (_, c)) in self.columns.iter().enumerate() {
                if k > 0 {
                    s.push(',');
                }
                c.csv_field(row, &mut s);
            }
            s.push('\n');
        }
        s
    }
}

#[cfg(feature = "parquet")]
mod parquet {
    //! Parquet through polars; compiled only with the `parquet` feature.
    use super::{Cells, Table};
    use polars::prelude::*;

    fn error(what: &str, e: PolarsError) -> String {
        format!("{what}: {e}")
    }

    impl Table {
        /// The table as a Parquet file's bytes (polars' error if it cannot).
        pub fn parquet(&self) -> Result<Vec<u8>, String> {
            let columns: Vec<Column> = self
                .columns
                .iter()
                .map(|(name, c)| {
                    let name = PlSmallStr::from(name.as_str());
                    match c {
                        Cells::Int(v) => Column::new(name, v),
                        Cells::Float(v) => Column::new(name, v),
                        Cells::Bool(v) => Column::new(name, v),
                        Cells::Text(v) => Column::new(name, v),
                    }
                })
                .collect();
            let mut df =
                DataFrame::new(self.rows(), columns).map_err(|e| error("parquet table", e))?;
            let mut buf = Vec::new();
            ParquetWriter::new(&mut buf)
                .finish(&mut df)
                .map_err(|e| error("parquet table", e))?;
            Ok(buf)
        }

        /// Read a Parquet file written by [`Table::parquet`] back into a table.
        pub fn from_parquet(bytes: &[u8]) -> Result<Table, String> {
            let df = ParquetReader::new(std::io::Cursor::new(bytes))
                .finish()
                .map_err(|e| error("parquet table", e))?;
            let mut t = Table::default();
            for col in df.columns() {
                let name = col.name().as_str();
                let s = col.as_materialized_series();
                let bad = |e| error(name, e);
                let cells = match s.dtype() {
                    DataType::Int64 => Cells::Int(s.i64().map_err(bad)?.iter().collect()),
                    DataType::Float64 => Cells::Float(
                        s.f64()
                            .map_err(bad)?
                            .iter()
                            .map(|x| x.unwrap_or(f64::NAN))
                            .collect(),
                    ),
                    DataType::Boolean => Cells::Bool(
                        s.bool()
                            .map_err(bad)?
                            .iter()
                            .map(|x| x.unwrap_or(false))
                            .collect(),
                    ),
                    DataType::String => Cells::Text(
                        s.str()
                            .map_err(bad)?
                            .iter()
                            .map(|x| x.map(str::to_string))
                            .collect(),
                    ),
                    other => {
                        return Err(error(
                            name,
                            PolarsError::ComputeError(
                                format!("column type {other} is not one a Table writes").into(),
                            ),
                        ))
                    }
                };
                t.push(name, cells);
            }
            Ok(t)
        }
    }
}

/// Write `table` as `DIR/NAME.csv` and, with the `parquet` feature, as
/// `DIR/NAME.parquet` beside it, each atomically; returns the paths written.
pub fn write_table(
    dir: &std::path::Path,
    name: &str,
    table: &Table,
) -> crate::Result<Vec<std::path::PathBuf>> {
    use crate::dump::writer::write_atomic;
    let csv = dir.join(format!("{name}.csv"));
    write_atomic(&csv, table.csv().as_bytes())?;
    #[allow(unused_mut)]
    let mut out = vec![csv];
    #[cfg(feature = "parquet")]
    {
        let pq = dir.join(format!("{name}.parquet"));
        let bytes = table.parquet().map_err(|m| crate::Error::Io {
            file: pq.clone(),
            source: std::io::Error::other(m),
        })?;
        write_atomic(&pq, &bytes)?;
        out.push(pq);
    }
    Ok(out)
}

#[cfg(test)]
mod tests {
    use super::*;

    fn sample() -> Table {
        let mut t = Table::default();
        t.ints("segment", [Some(1), None, Some(-3)])
            .floats("x", [0.1, f64::NAN, -2.5e-300])
            .bools("ok", [true, false, true])
            .texts(
                "what",
                [Some("a, \"b\"".into()), None, Some("plain".into())],
            );
        t
    }

    #[test]
    fn csv_writes_every_type_and_quotes_only_where_needed() {
        assert_eq!(
            sample().csv(),
            "segment,x,ok,what\n1,1e-1,true,\"a, \"\"b\"\"\"\n,NaN,false,\n-3,-2.5e-300,true,plain\n"
        );
    }

    #[test]
    #[should_panic(expected = "column y has 1 rows")]
    fn columns_of_unequal_length_are_refused() {
        let mut t = Table::default();
        t.floats("x", [1.0, 2.0]).floats("y", [1.0]);
    }

    #[cfg(feature = "parquet")]
    #[test]
    fn parquet_reads_back_to_the_same_values() {
        let t = sample();
        let back = Table::from_parquet(&t.parquet().expect("write")).expect("read");
        assert_eq!(back.names(), t.names());
        // NaN ≠ NaN: compare the CSV, whose floats are exact
        assert_eq!(back.csv(), t.csv());
    }
}
