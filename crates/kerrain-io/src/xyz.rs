//! Plain-text point files (XYZ, CSV): one point per line, fields separated by spaces,
//! tabs, commas or semicolons, lines starting with `#` and blank lines skipped, columns
//! beyond the ones needed ignored. A first line with no number in it is a header; when it
//! names `x`, `y` and `z` columns, those are read.

use std::io::{BufRead, Write};
use std::path::{Path, PathBuf};

use crate::points::{PointChunk, PointReader};
use crate::IoError;

fn split_fields(line: &str) -> impl Iterator<Item = &str> {
    line.split(|c: char| c.is_whitespace() || c == ',' || c == ';')
        .filter(|f| !f.is_empty())
}

/// Streams `x y z` points from a text file.
pub struct TextReader {
    path: PathBuf,
    lines: std::io::Lines<std::io::BufReader<std::fs::File>>,
    line_no: usize,
    columns: Option<[usize; 3]>,
}

impl TextReader {
    pub fn open(path: &Path) -> Result<Self, IoError> {
        let file = std::fs::File::open(path).map_err(|e| IoError::os(path, e))?;
        Ok(Self {
            path: path.to_path_buf(),
            lines: std::io::BufReader::new(file).lines(),
            line_no: 0,
            columns: None,
        })
    }

    fn parse(&mut self, line: &str) -> Result<Option<[f64; 3]>, IoError> {
        let (path, n) = (&self.path, self.line_no);
        if self.columns.is_none() {
            let names: Vec<String> = split_fields(line).map(|f| f.to_ascii_lowercase()).collect();
            if names.iter().all(|f| f.parse::<f64>().is_err()) {
                let find = |c: &str| names.iter().position(|f| f == c);
                self.columns = Some(match (find("x"), find("y"), find("z")) {
                    (Some(x), Some(y), Some(z)) => [x, y, z],
                    _ => [0, 1, 2],
                });
                return Ok(None);
            }
            self.columns = Some([0, 1, 2]);
        }
        let cols = self.columns.expect("set above");
        let fields: Vec<&str> = split_fields(line).collect();
        let mut row = [0.0; 3];
        for (k, slot) in row.iter_mut().enumerate() {
            let field = fields.get(cols[k]).ok_or_else(|| {
                IoError::new(
                    path,
                    Some(n),
                    format!(
                        "expected 3 numbers, found {}: '{line}'",
                        fields.len().min(k)
                    ),
                )
            })?;
            let v: f64 = field
                .parse()
                .map_err(|_| IoError::new(path, Some(n), format!("'{field}' is not a number")))?;
            if !v.is_finite() {
                return Err(IoError::new(
                    path,
                    Some(n),
                    format!("'{field}' is not a finite number"),
                ));
            }
            *slot = v;
        }
        Ok(Some(row))
    }
}

impl PointReader for TextReader {
    fn format(&self) -> &'static str {
        "xyz"
    }

    fn next_chunk(&mut self, max: usize) -> Result<Option<PointChunk>, IoError> {
        let mut xyz = Vec::new();
        while xyz.len() < max {
            let Some(line) = self.lines.next() else { break };
            self.line_no += 1;
            let line = line.map_err(|e| {
                let msg = if e.kind() == std::io::ErrorKind::InvalidData {
                    "not UTF-8 text".to_string()
                } else {
                    e.to_string()
                };
                IoError::new(&self.path, Some(self.line_no), msg)
            })?;
            let line = line.trim();
            if line.is_empty() || line.starts_with('#') {
                continue;
            }
            if let Some(p) = self.parse(line)? {
                xyz.push(p);
            }
        }
        Ok((!xyz.is_empty()).then_some(PointChunk { xyz, class: None }))
    }
}

fn parse_rows<const N: usize>(path: &Path) -> Result<Vec<[f64; N]>, IoError> {
    if path.is_dir() {
        return Err(IoError::new(
            path,
            None,
            "is a directory, expected a point file",
        ));
    }
    let bytes = std::fs::read(path).map_err(|e| IoError::os(path, e))?;
    let text = std::str::from_utf8(&bytes).map_err(|e| {
        let line = bytes[..e.valid_up_to()]
            .iter()
            .filter(|&&b| b == b'\n')
            .count()
            + 1;
        IoError::new(path, Some(line), "not UTF-8 text")
    })?;
    let mut out = Vec::new();
    for (i, raw) in text.lines().enumerate() {
        let line = raw.trim();
        if line.is_empty() || line.starts_with('#') {
            continue;
        }
        let mut row = [0.0; N];
        let mut fields = line.split_whitespace();
        for (k, slot) in row.iter_mut().enumerate() {
            let field = fields.next().ok_or_else(|| {
                IoError::new(
                    path,
                    Some(i + 1),
                    format!("expected {N} numbers, found {k}: '{line}'"),
                )
            })?;
            let v: f64 = field.parse().map_err(|_| {
                IoError::new(path, Some(i + 1), format!("'{field}' is not a number"))
            })?;
            if !v.is_finite() {
                return Err(IoError::new(
                    path,
                    Some(i + 1),
                    format!("'{field}' is not a finite number"),
                ));
            }
            *slot = v;
        }
        out.push(row);
    }
    Ok(out)
}

/// Reads `x y z` points from any format [`crate::points::open`] knows.
pub fn read_points(path: &Path) -> Result<Vec<[f64; 3]>, IoError> {
    crate::points::read_all(path)
}

/// Writes `header` (lines starting with `#`), then one `x y z` line per point, through
/// [`crate::write_atomic`]: with `decimals`, every coordinate with that many decimals, else
/// in the shortest form that reads back exactly.
pub fn write_points(
    path: &Path,
    header: &str,
    points: &[[f64; 3]],
    decimals: Option<usize>,
) -> Result<(), IoError> {
    crate::write_atomic(path, |w| {
        writeln!(w, "{header}")?;
        for p in points {
            match decimals {
                Some(d) => writeln!(w, "{:.d$} {:.d$} {:.d$}", p[0], p[1], p[2])?,
                None => writeln!(w, "{} {} {}", p[0], p[1], p[2])?,
            }
        }
        Ok(())
    })
}

/// Reads `x y` query locations.
pub fn read_queries(path: &Path) -> Result<Vec<[f64; 2]>, IoError> {
    parse_rows::<2>(path)
}

#[cfg(test)]
mod tests {
    use super::*;

    fn file(name: &str, text: &str) -> std::path::PathBuf {
        let dir = std::env::temp_dir().join(format!("kerrain-io-{}", std::process::id()));
        std::fs::create_dir_all(&dir).unwrap();
        let p = dir.join(name);
        std::fs::write(&p, text).unwrap();
        p
    }

    #[test]
    fn reads_comments_extra_columns_and_blank_lines() {
        let p = file("ok.xyz", "# header\n1 2 3 9 9\n\n  4\t5 6\n");
        assert_eq!(
            read_points(&p).unwrap(),
            vec![[1.0, 2.0, 3.0], [4.0, 5.0, 6.0]]
        );
        assert_eq!(read_queries(&p).unwrap(), vec![[1.0, 2.0], [4.0, 5.0]]);
    }

    #[test]
    fn reads_csv_with_a_header_naming_the_columns() {
        let p = file("pts.csv", "id,z,x,y\n7,3.5,1,2\n8;4.5;5;6\n");
        assert_eq!(
            read_points(&p).unwrap(),
            vec![[1.0, 2.0, 3.5], [5.0, 6.0, 4.5]]
        );
    }

    #[test]
    fn errors_name_file_and_line() {
        let e = read_points(&file("bad.xyz", "1 2 3\n1 x 3\n")).unwrap_err();
        assert_eq!(e.line, Some(2));
        assert!(
            e.to_string().contains("bad.xyz:2: 'x' is not a number"),
            "{e}"
        );
        let e = read_points(&file("nan.xyz", "1 2 3\n\n1 2 NaN\n")).unwrap_err();
        assert!(
            e.to_string()
                .ends_with("nan.xyz:3: 'NaN' is not a finite number"),
            "{e}"
        );
        let e = read_points(&file("short.xyz", "1 2 3\n1 2\n")).unwrap_err();
        assert!(
            e.to_string()
                .contains("short.xyz:2: expected 3 numbers, found 2"),
            "{e}"
        );
    }
}
