//! Plain-text point files: one point per line, fields separated by whitespace, lines
//! starting with `#` and blank lines skipped, columns beyond the ones needed ignored.

use std::path::Path;

use crate::IoError;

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

/// Reads `x y z` points.
pub fn read_points(path: &Path) -> Result<Vec<[f64; 3]>, IoError> {
    parse_rows::<3>(path)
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
        let e = read_points(&file("short.xyz", "1 2\n")).unwrap_err();
        assert!(
            e.to_string()
                .contains("short.xyz:1: expected 3 numbers, found 2"),
            "{e}"
        );
    }
}
