//! Typed access to a pickled `ScenarioDescription`: dict keys, strings, numbers, and
//! numeric tables that may be numpy arrays or nested lists / tuples, every error naming the
//! file and the key path.

use super::pickle::Value;
use super::ImportError;
use std::collections::BTreeMap;
use std::path::Path;

/// The error for `field` of the file at `path`.
pub(crate) fn field_err(
    path: &Path,
    field: impl Into<String>,
    problem: impl Into<String>,
) -> ImportError {
    ImportError::Field {
        path: path.to_owned(),
        field: field.into(),
        problem: problem.into(),
    }
}

/// `parent.key`, or `key` at the top.
pub(crate) fn join(parent: &str, key: &str) -> String {
    if parent.is_empty() {
        key.to_owned()
    } else {
        format!("{parent}.{key}")
    }
}

/// A short name of a value's type for error messages.
pub(crate) fn type_name(v: &Value) -> &'static str {
    match v {
        Value::None => "None",
        Value::Bool(_) => "a bool",
        Value::Int(_) => "an int",
        Value::Float(_) => "a float",
        Value::Str(_) => "a str",
        Value::Bytes(_) => "bytes",
        Value::List(_) => "a list",
        Value::Tuple(_) => "a tuple",
        Value::Set(_) => "a set",
        Value::Dict(_) => "a dict",
        Value::Array(_) => "a numpy array",
    }
}

/// A dict's (str key, value) entries, in file order.
pub(crate) fn entries<'v>(
    v: &'v Value,
    path: &Path,
    field: &str,
) -> Result<Vec<(&'v str, &'v Value)>, ImportError> {
    match v {
        Value::Dict(items) => items
            .iter()
            .map(|(k, x)| match k {
                Value::Str(s) => Ok((s.as_str(), x)),
                other => Err(field_err(
                    path,
                    field,
                    format!("expected str keys, found {}", type_name(other)),
                )),
            })
            .collect(),
        other => Err(field_err(
            path,
            field,
            format!("expected a dict, found {}", type_name(other)),
        )),
    }
}

/// The value of `key` in the dict `v`, if present.
pub(crate) fn get<'v>(v: &'v Value, key: &str) -> Option<&'v Value> {
    match v {
        Value::Dict(items) => items
            .iter()
            .find(|(k, _)| matches!(k, Value::Str(s) if s == key))
            .map(|(_, x)| x),
        _ => None,
    }
}

/// The value of the required `key` of the dict `v` at `parent`.
pub(crate) fn req<'v>(
    v: &'v Value,
    path: &Path,
    parent: &str,
    key: &str,
) -> Result<&'v Value, ImportError> {
    if !matches!(v, Value::Dict(_)) {
        return Err(field_err(
            path,
            parent,
            format!("expected a dict, found {}", type_name(v)),
        ));
    }
    get(v, key).ok_or_else(|| field_err(path, join(parent, key), "missing"))
}

/// A string.
pub(crate) fn string<'v>(v: &'v Value, path: &Path, field: &str) -> Result<&'v str, ImportError> {
    match v {
        Value::Str(s) => Ok(s),
        other => Err(field_err(
            path,
            field,
            format!("expected a str, found {}", type_name(other)),
        )),
    }
}

/// An id: a str, or an int written as its decimal string (Waymo's lane ids).
pub(crate) fn id(v: &Value, path: &Path, field: &str) -> Result<String, ImportError> {
    match v {
        Value::Str(s) => Ok(s.clone()),
        Value::Int(i) => Ok(i.to_string()),
        other => Err(field_err(
            path,
            field,
            format!("expected a str or int id, found {}", type_name(other)),
        )),
    }
}

/// A number (int, float or bool).
pub(crate) fn number(v: &Value, path: &Path, field: &str) -> Result<f64, ImportError> {
    match v {
        Value::Int(i) => Ok(*i as f64),
        Value::Float(f) => Ok(*f),
        Value::Bool(b) => Ok(if *b { 1.0 } else { 0.0 }),
        Value::Array(a) if a.data.len() == 1 => Ok(a.data.get_f64(0).unwrap_or(f64::NAN)),
        other => Err(field_err(
            path,
            field,
            format!("expected a number, found {}", type_name(other)),
        )),
    }
}

/// A numeric table: `rows` x `cols` values in row order; `cols` is 1 for a flat sequence.
#[derive(Debug, Clone, PartialEq)]
pub(crate) struct Table {
    /// Number of rows.
    pub rows: usize,
    /// Number of columns.
    pub cols: usize,
    /// The values, row by row.
    pub data: Vec<f64>,
}

impl Table {
    /// Value at (`r`, `c`).
    pub fn at(&self, r: usize, c: usize) -> f64 {
        self.data[r * self.cols + c]
    }
}

/// A numeric table from a numpy array of 1 or 2 dimensions, or from a list / tuple of
/// numbers, or of equally long lists / tuples of numbers.
pub(crate) fn table(v: &Value, path: &Path, field: &str) -> Result<Table, ImportError> {
    match v {
        Value::Array(a) => {
            let (rows, cols) = match a.shape.as_slice() {
                [n] => (*n, 1),
                [n, m] => (*n, *m),
                s => {
                    return Err(field_err(
                        path,
                        field,
                        format!("expected a 1- or 2-dimensional array, found shape {s:?}"),
                    ))
                }
            };
            let data = (0..a.data.len())
                .map(|i| a.data.get_f64(i).unwrap_or(f64::NAN))
                .collect();
            Ok(Table { rows, cols, data })
        }
        Value::List(items) | Value::Tuple(items) => {
            let Some(first) = items.first() else {
                return Ok(Table {
                    rows: 0,
                    cols: 1,
                    data: vec![],
                });
            };
            match first {
                Value::List(_) | Value::Tuple(_) | Value::Array(_) => {
                    let mut data = Vec::new();
                    let mut cols = None;
                    for (r, row) in items.iter().enumerate() {
                        let f = format!("{field}[{r}]");
                        let t = table(row, path, &f)?;
                        if t.cols != 1 {
                            return Err(field_err(path, f, "expected a row of numbers"));
                        }
                        if *cols.get_or_insert(t.rows) != t.rows {
                            return Err(field_err(
                                path,
                                f,
                                format!(
                                    "row of {} values, the first row has {}",
                                    t.rows,
                                    cols.unwrap_or(0)
                                ),
                            ));
                        }
                        data.extend(t.data);
                    }
                    Ok(Table {
                        rows: items.len(),
                        cols: cols.unwrap_or(0),
                        data,
                    })
                }
                _ => {
                    let data = items
                        .iter()
                        .enumerate()
                        .map(|(i, x)| number(x, path, &format!("{field}[{i}]")))
                        .collect::<Result<Vec<_>, _>>()?;
                    Ok(Table {
                        rows: data.len(),
                        cols: 1,
                        data,
                    })
                }
            }
        }
        other => Err(field_err(
            path,
            field,
            format!(
                "expected a numpy array or a list of numbers, found {}",
                type_name(other)
            ),
        )),
    }
}

/// Points (x, y) from a table of 2 or more columns (a 3rd column, z or yaw, is ignored),
/// every coordinate finite.
pub(crate) fn points(v: &Value, path: &Path, field: &str) -> Result<Vec<[f64; 2]>, ImportError> {
    let t = table(v, path, field)?;
    if t.rows == 0 {
        return Ok(vec![]);
    }
    if t.cols < 2 {
        return Err(field_err(
            path,
            field,
            format!(
                "expected points of shape (N, 2) or (N, 3), found ({}, {})",
                t.rows, t.cols
            ),
        ));
    }
    (0..t.rows)
        .map(|r| {
            let p = [t.at(r, 0), t.at(r, 1)];
            if p[0].is_finite() && p[1].is_finite() {
                Ok(p)
            } else {
                Err(field_err(
                    path,
                    format!("{field}[{r}]"),
                    "non-finite coordinate",
                ))
            }
        })
        .collect()
}

/// The str keys of a dict (a dataset summary's file names).
pub(crate) fn dict_keys(v: &Value, path: &Path, field: &str) -> Result<Vec<String>, ImportError> {
    Ok(entries(v, path, field)?
        .into_iter()
        .map(|(k, _)| k.to_owned())
        .collect())
}

/// A dict of str to str (a dataset mapping).
pub(crate) fn string_map(v: &Value, path: &Path) -> Result<BTreeMap<String, String>, ImportError> {
    entries(v, path, "")?
        .into_iter()
        .map(|(k, x)| Ok((k.to_owned(), string(x, path, k)?.to_owned())))
        .collect()
}
