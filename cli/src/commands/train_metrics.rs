//! The metrics files of a `capture train` run: `metrics.jsonl`, one JSON object per record,
//! and `metrics.csv`, the same records as rows. Both are written from one `Serialize` record:
//! the CSV's columns are the record's fields in their order, a nested struct's fields as
//! `<field>_<name>` (`demonstration_ends_captured`), so a field added to the record appears in
//! both files without a second list to keep in step.

use anyhow::Context;
use serde::de::{DeserializeOwned, DeserializeSeed, Deserializer, MapAccess, Visitor};
use serde::{Deserialize, Serialize};
use std::io::Write;
use std::path::Path;

/// Episodes by how they ended ([`capture_actor::EndCounts`], whose fields and order these
/// are), counted over every invocation of a run: a resumed run adds its actor's counts to
/// those of the record it resumed from.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq, Serialize, Deserialize)]
#[serde(default)]
pub struct Ends {
    pub enclosed: u64,
    pub captured: u64,
    pub success: u64,
    pub arm_contact: u64,
    pub palm_contact: u64,
    pub finger_contact: u64,
    pub target_lost: u64,
    pub diverged: u64,
    pub time_limit: u64,
}

impl Ends {
    /// These counts (the earlier invocations') plus `counts` (this invocation's actor's).
    pub fn plus(self, counts: capture_actor::EndCounts) -> Self {
        // Every field named: a count added to `EndCounts` fails to compile here until it is
        // added to the metrics too.
        let capture_actor::EndCounts {
            enclosed,
            captured,
            success,
            arm_contact,
            palm_contact,
            finger_contact,
            target_lost,
            diverged,
            time_limit,
        } = counts;
        Self {
            enclosed: self.enclosed + enclosed,
            captured: self.captured + captured,
            success: self.success + success,
            arm_contact: self.arm_contact + arm_contact,
            palm_contact: self.palm_contact + palm_contact,
            finger_contact: self.finger_contact + finger_contact,
            target_lost: self.target_lost + target_lost,
            diverged: self.diverged + diverged,
            time_limit: self.time_limit + time_limit,
        }
    }

    /// Episodes counted: one end reason each.
    pub fn episodes(&self) -> u64 {
        self.success
            + self.arm_contact
            + self.palm_contact
            + self.finger_contact
            + self.target_lost
            + self.diverged
            + self.time_limit
    }
}

/// The CSV column names of `record`: its fields in order, a nested struct's fields prefixed
/// with the struct's field name and `_`.
pub fn csv_columns(record: &impl Serialize) -> anyhow::Result<Vec<String>> {
    // serde_json keeps the fields' order in its text (its `Value` would sort them).
    let json = serde_json::to_string(record)?;
    let mut columns = Vec::new();
    let mut deserializer = serde_json::Deserializer::from_str(&json);
    Columns {
        name: String::new(),
        out: &mut columns,
    }
    .deserialize(&mut deserializer)?;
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
}

impl MetricsFiles {
    /// Opens both files in `dir`. A `metrics.csv` whose header is not `columns` (none yet, or
    /// one of an older version of the record) is first written anew from the records of
    /// `metrics.jsonl`, each read as `R` (fields it lacks take `R`'s defaults), so that every
    /// row has the header's columns.
    pub fn open<R: Serialize + DeserializeOwned>(
        dir: &Path,
        columns: &[String],
    ) -> anyhow::Result<Self> {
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
            .with_context(|| format!("cannot open {}", jsonl_path.display()))?;
        let file = std::fs::OpenOptions::new()
            .append(true)
            .open(&csv_path)
            .with_context(|| format!("cannot open {}", csv_path.display()))?;
        let csv = csv::WriterBuilder::new()
            .has_headers(false)
            .from_writer(file);
        Ok(Self { jsonl, csv })
    }

    /// Appends `record` to both files.
    pub fn append(&mut self, record: &impl Serialize) -> anyhow::Result<()> {
        writeln!(self.jsonl, "{}", serde_json::to_string(record)?)?;
        self.csv.serialize(record)?;
        self.csv.flush()?;
        Ok(())
    }
}

/// Writes `csv_path` with the header `columns` and one row per record of `jsonl_path` (which
/// may not exist yet), through a temporary file renamed into place.
fn rewrite_csv<R: Serialize + DeserializeOwned>(
    jsonl_path: &Path,
    csv_path: &Path,
    columns: &[String],
) -> anyhow::Result<()> {
    let text = match std::fs::read_to_string(jsonl_path) {
        Ok(text) => text,
        Err(error) if error.kind() == std::io::ErrorKind::NotFound => String::new(),
        Err(error) => {
            return Err(error).with_context(|| format!("cannot read {}", jsonl_path.display()));
        }
    };
    let temporary = csv_path.with_extension("csv.tmp");
    let mut writer = csv::WriterBuilder::new()
        .has_headers(false)
        .from_path(&temporary)
        .with_context(|| format!("cannot write {}", temporary.display()))?;
    writer.write_record(columns)?;
    for line in text.lines() {
        if let Ok(record) = serde_json::from_str::<R>(line) {
            writer.serialize(&record)?;
        }
    }
    writer.flush()?;
    drop(writer);
    std::fs::rename(&temporary, csv_path)
        .with_context(|| format!("cannot write {}", csv_path.display()))?;
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;

    #[derive(Debug, Default, Serialize, Deserialize)]
    #[serde(default)]
    struct Row {
        wall_s: f64,
        rate: Option<f64>,
        ends: Ends,
        demonstration_ends: Ends,
    }

    #[test]
    fn nested_counts_become_prefixed_columns_in_field_order() -> anyhow::Result<()> {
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
    fn an_older_csv_is_rewritten_from_the_jsonl_with_every_column() -> anyhow::Result<()> {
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
