//! The bench's CSV files, written and read by the `csv` crate: a row type's serde field names
//! are the header, so columns cannot drift from the struct, and quoting is the crate's.

use anyhow::{Context, Result};
use std::collections::HashMap;
use std::path::Path;

/// Rows as a CSV whose header is their field names (`csv` + serde: any row type of the bench).
pub fn write<T: serde::Serialize>(path: &Path, rows: &[T]) -> Result<()> {
    let mut w = csv::Writer::from_path(path).with_context(|| format!("cannot write {}", path.display()))?;
    for r in rows {
        w.serialize(r).with_context(|| format!("cannot write {}", path.display()))?;
    }
    w.flush().with_context(|| format!("cannot write {}", path.display()))?;
    Ok(())
}

/// A CSV file as header-keyed records (every record must have the header's field count).
pub fn read_records(path: &Path) -> Result<Vec<HashMap<String, String>>> {
    let r = csv::Reader::from_path(path).with_context(|| format!("cannot read {}", path.display()))?;
    records(r, &path.display().to_string())
}

/// CSV text (a header line first) as header-keyed records; `what` names it in errors.
pub fn parse_records(text: &str, what: &str) -> Result<Vec<HashMap<String, String>>> {
    records(csv::Reader::from_reader(text.as_bytes()), what)
}

fn records<R: std::io::Read>(mut r: csv::Reader<R>, what: &str) -> Result<Vec<HashMap<String, String>>> {
    let header: Vec<String> = r.headers().with_context(|| format!("{what}: no CSV header"))?.iter().map(String::from).collect();
    let mut out = Vec::new();
    for rec in r.records() {
        let rec = rec.with_context(|| format!("{what}: a malformed CSV record"))?;
        out.push(header.iter().cloned().zip(rec.iter().map(String::from)).collect());
    }
    Ok(out)
}

#[cfg(test)]
mod tests {
    #[test]
    fn quoted_fields_round_trip_and_a_short_record_is_refused() {
        #[derive(serde::Serialize)]
        struct R {
            name: String,
            x: f64,
        }
        let dir = tempfile::tempdir().unwrap();
        let p = dir.path().join("r.csv");
        super::write(&p, &[R { name: "a, \"b\"".into(), x: 0.5 }]).unwrap();
        let recs = super::read_records(&p).unwrap();
        assert_eq!((recs[0]["name"].as_str(), recs[0]["x"].as_str()), ("a, \"b\"", "0.5"));
        assert!(super::parse_records("a,b\n1\n", "short").is_err());
    }
}
