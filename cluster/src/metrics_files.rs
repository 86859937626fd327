//! The metrics files of a training run: `metrics.jsonl`, one JSON object per record, and
//! `metrics.csv`, the same records as rows. Both are written from one `Serialize` record
//! ([`crate::record::Record`]): the CSV's columns are the record's fields in their order, a
//! nested struct's fields as `<field>_<name>` (`demonstration_ends_captured`), so a field added
//! to the record appears in both files without a second list to keep in step.

use crate::error::ClusterError;
use serde::Serialize;
use serde::de::{DeserializeOwned, DeserializeSeed, Deserializer, MapAccess, Visitor};
use std::io::Write;
use std::path::Path;

fn failed(path: &Path, error: impl std::fmt::Display) -> ClusterError {
    ClusterError::Metrics {
        path: path.display().to_string(),
        message: error.to_string(),
    }
}

/// The CSV column names of `record`: its fields in order, a nested struct's fields prefixed
/// with the struct's field name and `_`.
pub fn csv_columns(record: &impl Serialize) -> Result<Vec<String>, ClusterError> {
    // serde_json keeps the fields' order in its text (its `Value` would sort them).
    let json = serde_json::to_string(record).map_err(|e| failed(Path::new("metrics.csv"), e))?;
    let mut columns = Vec::new();
    let mut deserializer = serde_json::Deserializer::from_str(&json);
    Columns {
        name: String::new(),
        out: &mut columns,
    }
    .deserialize(&mut deserializer)
    .map_err(|e| failed(Path::new("metrics.csv"), e))?;
    Ok(columns)
}

/// Collects the column names of one JSON value: `name` for a scalar, `name_key…` inside an
/// object.
struct Columns<'a> {
    name: String,
    out: &'a mut Vec<String>,
}

impl<'de> DeserializeSeed<'de> for Columns<'_> {
    type Value = ();

    fn deserialize<D: Deserializer<'de>>(self, deserializer: D) -> Result<(), D::Error> {
        deserializer.deserialize_any(self)
    }
}

impl Columns<'_> {
    fn scalar<E>(self) -> Result<(), E> {
        self.out.push(self.name);
        Ok(())
    }
}

impl<'de> Visitor<'de> for Columns<'_> {
    type Value = ();

    fn expecting(&self, formatter: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        formatter.write_str("a metrics record of numbers, strings and nested records")
    }

    fn visit_map<A: MapAccess<'de>>(self, mut map: A) -> Result<(), A::Error> {
        while let Some(key) = map.next_key::<String>()? {
            let name = if self.name.is_empty() {
                key
            } else {
                format!("{}_{key}", self.name)
            };
            map.next_value_seed(Columns {
                name,
                out: &mut *self.out,
            })?;
        }
        Ok(())
    }

    fn visit_bool<E>(self, _: bool) -> Result<(), E> {
        self.scalar()
    }

    fn visit_i64<E>(self, _: i64) -> Result<(), E> {
        self.scalar()
    }

    fn visit_u64<E>(self, _: u64) -> Result<(), E> {
        self.scalar()
    }

    fn visit_f64<E>(self, _: f64) -> Result<(), E> {
        self.scalar()
    }

    fn visit_str<E>(self, _: &str) -> Result<(), E> {
        self.scalar()
    }

    /// A `None` field (JSON null): an empty cell.
    fn visit_unit<E>(self) -> Result<(), E> {
        self.scalar()
    }
}

/// The last record of `dir/metrics.jsonl` that parses as `R`, if any.
pub fn last_record<R: DeserializeOwned>(dir: &Path) -> Option<R> {
    let text = std::fs::read_to_string(dir.join("metrics.jsonl")).ok()?;
    text.lines()
        .rev()
        .find_map(|line| serde_json::from_str(line).ok())
}

/// `metrics.jsonl` and `metrics.csv` of a run directory, open for appending.
#[derive(Debug)]
pub struct MetricsFiles {
    jsonl: std::fs::File,
    csv: csv::Writer<std::fs::File>,
    jsonl_path: std::path::PathBuf,
    csv_path: std::path::PathBuf,
}

impl MetricsFiles {
    /// Opens both files in `dir`. A `metrics.csv` whose header is not `columns` (none yet, or
    /// one of an older version of the record) is first written anew from the records of
    /// `metrics.jsonl`, each read as `R` (fields it lacks take `R`'s defaults), so that every
    /// row has the header's columns.
    pub fn open<R: Serialize + DeserializeOwned>(
        dir: &Path,
        columns: &[String],
    ) -> Result<Self, ClusterError> {
        let jsonl_path = dir.join("metrics.jsonl");
        let csv_path = dir.join("metrics.csv");
        let header = std::fs::read_to_string(&csv_path)
            .ok()
            .and_then(|text| text.lines().next().map(str::to_owned));
        if header.as_deref() != Some(columns.join(",").as_str()) {
            rewrite_csv::<R>(&jsonl_path, &csv_path, columns)?;
        }
        let jsonl = std::fs::OpenOptions::new()
            .create(true)
            .append(true)
            .open(&jsonl_path)
            .map_err(|e| failed(&jsonl_path, e))?;
        let file = std::fs::OpenOptions::new()
            .append(true)
            .open(&csv_path)
            .map_err(|e| failed(&csv_path, e))?;
        let csv = csv::WriterBuilder::new()
            .has_headers(false)
            .from_writer(file);
        Ok(Self {
            jsonl,
            csv,
            jsonl_path,
            csv_path,
        })
    }

    /// Appends `record` to both files.
    pub fn append(&mut self, record: &impl Serialize) -> Result<(), ClusterError> {
        let line = serde_json::to_string(record).map_err(|e| failed(&self.jsonl_path, e))?;
        writeln!(self.jsonl, "{line}").map_err(|e| failed(&self.jsonl_path, e))?;
        self.csv
            .serialize(record)
            .map_err(|e| failed(&self.csv_path, e))?;
        self.csv.flush().map_err(|e| failed(&self.csv_path, e))
    }
}

/// Writes `csv_path` with the header `columns` and one row per record of `jsonl_path` (which
/// may not exist yet), through a temporary file renamed into place.
fn rewrite_csv<R: Serialize + DeserializeOwned>(
    jsonl_path: &Path,
    csv_path: &Path,
    columns: &[String],
) -> Result<(), ClusterError> {
    let text = match std::fs::read_to_string(jsonl_path) {
        Ok(text) => text,
        Err(error) if error.kind() == std::io::ErrorKind::NotFound => String::new(),
        Err(error) => return Err(failed(jsonl_path, error)),
    };
    let temporary = csv_path.with_extension("csv.tmp");
    let mut writer = csv::WriterBuilder::new()
        .has_headers(false)
        .from_path(&temporary)
        .map_err(|e| failed(&temporary, e))?;
    writer
        .write_record(columns)
        .map_err(|e| failed(&temporary, e))?;
    for line in text.lines() {
        if let Ok(record) = serde_json::from_str::<R>(line) {
            writer
                .serialize(&record)
                .map_err(|e| failed(&temporary, e))?;
        }
    }
    writer.flush().map_err(|e| failed(&temporary, e))?;
    drop(writer);
    std::fs::rename(&temporary, csv_path).map_err(|e| failed(csv_path, e))
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::record::Ends;
    use serde::Deserialize;

    #[derive(Debug, Default, Serialize, Deserialize)]
    #[serde(default)]
    struct Row {
        wall_s: f64,
        rate: Option<f64>,
        ends: Ends,
        demonstration_ends: Ends,
    }

    #[test]
    fn nested_counts_become_prefixed_columns_in_field_order()
    -> Result<(), Box<dyn std::error::Error>> {
        let columns = csv_columns(&Row::default())?;
        assert_eq!(columns[..3], ["wall_s", "rate", "ends_enclosed"]);
        assert!(columns.contains(&"demonstration_ends_time_limit".to_string()));
        assert_eq!(columns.len(), 2 + 2 * 9);
        // `None` and `Some` give the same columns.
        let some = Row {
            rate: Some(0.5),
            ..Row::default()
        };
        assert_eq!(csv_columns(&some)?, columns);
        Ok(())
    }

    #[test]
    fn an_older_csv_is_rewritten_from_the_jsonl_with_every_column()
    -> Result<(), Box<dyn std::error::Error>> {
        let dir = tempfile::tempdir()?;
        // A record of an older version (no demonstration_ends) and a CSV without those columns.
        std::fs::write(
            dir.path().join("metrics.jsonl"),
            "{\"wall_s\":5.0,\"rate\":null,\"ends\":{\"success\":2}}\n",
        )?;
        std::fs::write(
            dir.path().join("metrics.csv"),
            "wall_s,rate,ends_success\n5,,2\n",
        )?;
        let columns = csv_columns(&Row::default())?;
        let mut files = MetricsFiles::open::<Row>(dir.path(), &columns)?;
        files.append(&Row {
            wall_s: 10.0,
            rate: Some(0.25),
            ..Row::default()
        })?;
        drop(files);
        let csv = std::fs::read_to_string(dir.path().join("metrics.csv"))?;
        let lines: Vec<&str> = csv.lines().collect();
        assert_eq!(lines.len(), 3, "{csv}");
        assert_eq!(lines[0], columns.join(","));
        for line in &lines[1..] {
            assert_eq!(line.split(',').count(), columns.len(), "{line}");
        }
        assert!(lines[1].starts_with("5.0,,0,0,2,"), "{}", lines[1]);
        assert!(lines[2].starts_with("10.0,0.25,"), "{}", lines[2]);
        let jsonl = std::fs::read_to_string(dir.path().join("metrics.jsonl"))?;
        assert_eq!(jsonl.lines().count(), 2);
        let last: Row = last_record(dir.path()).expect("a record");
        assert_eq!(last.wall_s, 10.0);
        Ok(())
    }
}
