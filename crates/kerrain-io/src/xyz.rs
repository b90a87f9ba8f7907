//! Plain-text point files (XYZ, CSV): one point per line, fields separated by spaces,
//! tabs, commas or semicolons, lines starting with `#` and blank lines skipped, columns
//! beyond the ones needed ignored. A first line with no number in it is a header; it must
//! name the `x`, `y` and `z` columns (case-insensitive, quoted or not, with the synonyms
//! of [`X_NAMES`], [`Y_NAMES`], [`Z_NAMES`]), and those are read.
//!
//! Refused with an error naming the line: a NUL byte (a binary file), decimal commas
//! (`5,12;9,50;0,02`: the comma would split each number in two), text that is not UTF-8.
//! A UTF-8 byte order mark at the start is skipped.

use std::io::{BufRead, Write};
use std::path::{Path, PathBuf};

use crate::points::{PointChunk, PointReader};
use crate::IoError;

/// Header names read as the x, y and z columns.
pub const X_NAMES: &[&str] = &["x", "easting", "east"];
pub const Y_NAMES: &[&str] = &["y", "northing", "north"];
pub const Z_NAMES: &[&str] = &["z", "elevation", "elev", "height", "altitude", "alt", "h"];

fn split_fields(line: &str) -> impl Iterator<Item = &str> {
    line.split(|c: char| c.is_whitespace() || c == ',' || c == ';')
        .filter(|f| !f.is_empty())
}

/// `line` for an error message: control characters escaped, at most 60 characters.
fn shown(line: &str) -> String {
    let mut out: String = line.chars().take(60).flat_map(char::escape_debug).collect();
    if line.chars().count() > 60 {
        out.push_str("...");
    }
    out
}

/// The checks every line gets before it is split: no NUL byte, no decimal comma. A field
/// between spaces, tabs or semicolons that reads as `digits,digits` is a decimal comma when
/// the line has such separators (a plain comma-separated line has none).
fn check_line(line: &str) -> Result<(), String> {
    if let Some(at) = line.find('\0') {
        return Err(format!(
            "NUL byte at column {}: not a text point file",
            at + 1
        ));
    }
    let outer: Vec<&str> = line
        .split(|c: char| c.is_whitespace() || c == ';')
        .filter(|f| !f.is_empty())
        .collect();
    let decimal_comma = |f: &&str| {
        let mut parts = f.trim_start_matches(['-', '+']).split(',');
        let is_digits = |p: Option<&str>| {
            p.is_some_and(|p| !p.is_empty() && p.bytes().all(|b| b.is_ascii_digit()))
        };
        is_digits(parts.next()) && is_digits(parts.next()) && parts.next().is_none()
    };
    if outer.len() >= 2 {
        if let Some(f) = outer.iter().find(|f| decimal_comma(f)) {
            return Err(format!(
                "'{}' has a decimal comma; kerrain reads '.' as the decimal mark (convert the file, e.g. sed 's/,/./g' once the separators are not commas)",
                shown(f)
            ));
        }
    }
    Ok(())
}

/// The column of `names`' first synonym in a header.
fn column(header: &[String], names: &[&str]) -> Option<usize> {
    header.iter().position(|f| names.contains(&f.as_str()))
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
        check_line(line).map_err(|m| IoError::new(path, Some(n), m))?;
        if self.columns.is_none() {
            let names: Vec<String> = split_fields(line)
                .map(|f| f.trim_matches(['"', '\'']).to_ascii_lowercase())
                .collect();
            if names.iter().all(|f| f.parse::<f64>().is_err()) {
                let found = (
                    column(&names, X_NAMES),
                    column(&names, Y_NAMES),
                    column(&names, Z_NAMES),
                );
                let (Some(x), Some(y), Some(z)) = found else {
                    return Err(IoError::new(
                        path,
                        Some(n),
                        format!(
                            "the header '{}' does not name x, y and z columns (accepted: {}; {}; {})",
                            shown(line),
                            X_NAMES.join("/"),
                            Y_NAMES.join("/"),
                            Z_NAMES.join("/")
                        ),
                    ));
                };
                self.columns = Some([x, y, z]);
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
                        "expected 3 numbers, found {}: '{}'",
                        fields.len().min(k),
                        shown(line)
                    ),
                )
            })?;
            let v: f64 = field.parse().map_err(|_| {
                IoError::new(path, Some(n), format!("'{}' is not a number", shown(field)))
            })?;
            if !v.is_finite() {
                return Err(IoError::new(
                    path,
                    Some(n),
                    format!("'{}' is not a finite number", shown(field)),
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
            let line = if self.line_no == 1 {
                line.trim_start_matches('\u{feff}')
            } else {
                &line
            };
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
    for (i, raw) in text.trim_start_matches('\u{feff}').lines().enumerate() {
        let line = raw.trim();
        if line.is_empty() || line.starts_with('#') {
            continue;
        }
        check_line(line).map_err(|m| IoError::new(path, Some(i + 1), m))?;
        let mut row = [0.0; N];
        let mut fields = line.split_whitespace();
        for (k, slot) in row.iter_mut().enumerate() {
            let field = fields.next().ok_or_else(|| {
                IoError::new(
                    path,
                    Some(i + 1),
                    format!("expected {N} numbers, found {k}: '{}'", shown(line)),
                )
            })?;
            let v: f64 = field.parse().map_err(|_| {
                IoError::new(
                    path,
                    Some(i + 1),
                    format!("'{}' is not a number", shown(field)),
                )
            })?;
            if !v.is_finite() {
                return Err(IoError::new(
                    path,
                    Some(i + 1),
                    format!("'{}' is not a finite number", shown(field)),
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
    fn header_synonyms_quotes_and_case_pick_the_columns() {
        for (name, text) in [
            ("syn1.csv", "id,easting,northing,elev\n7,1,2,3\n"),
            ("syn2.csv", "id,x,y,height\n7,1,2,3\n"),
            ("syn3.csv", "\"id\",\"x\",\"y\",\"z\"\n7,1,2,3\n"),
            (
                "syn4.csv",
                "\u{feff}ID;Easting;Northing;Elevation\n7;1;2;3\n",
            ),
        ] {
            assert_eq!(
                read_points(&file(name, text)).unwrap(),
                vec![[1.0, 2.0, 3.0]],
                "{name}"
            );
        }
        let e = read_points(&file("noz.csv", "id,x,y,intensity\n7,1,2,3\n")).unwrap_err();
        assert!(
            e.to_string()
                .contains("noz.csv:1: the header 'id,x,y,intensity' does not name x, y and z"),
            "{e}"
        );
    }

    #[test]
    fn refuses_decimal_commas_nul_bytes_and_shows_no_raw_control_characters() {
        for text in ["5,12;9,50;0,02\n", "5,12 9,50 0,02\n"] {
            let e = read_points(&file("comma.txt", text)).unwrap_err();
            assert!(
                e.to_string()
                    .contains("comma.txt:1: '5,12' has a decimal comma"),
                "{e}"
            );
        }
        // A plain comma-separated line is not a decimal comma.
        assert_eq!(
            read_points(&file("csv.txt", "5,12,9\n")).unwrap(),
            vec![[5.0, 12.0, 9.0]]
        );
        let e = read_points(&file("nul.txt", "1 2 3\n1 2\u{0}3\n")).unwrap_err();
        assert_eq!(e.to_string().lines().count(), 1);
        assert!(
            e.to_string()
                .ends_with("nul.txt:2: NUL byte at column 4: not a text point file"),
            "{e}"
        );
        let e = read_points(&file("ctl.txt", "1 2 \u{1b}[31m\n")).unwrap_err();
        assert!(!e.to_string().contains('\u{1b}'), "{e}");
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
