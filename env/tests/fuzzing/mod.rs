//! Mutators for the fuzz tests (shared by the crates' fuzz tests through `#[path]`): byte
//! edits of a file, and structural edits of a JSON document.

#![allow(dead_code)] // each test crate uses its part

use proptest::prelude::*;
use serde_json::Value;
use std::path::{Path, PathBuf};
use std::sync::OnceLock;

/// Cases per fuzz test: `GAPSIM_FUZZ_CASES` (`make fuzz` sets thousands), else 32.
pub fn cases() -> u32 {
    std::env::var("GAPSIM_FUZZ_CASES")
        .ok()
        .and_then(|v| v.parse().ok())
        .unwrap_or(32)
}

/// A scratch folder for this test process (created once).
pub fn scratch() -> &'static Path {
    static DIR: OnceLock<PathBuf> = OnceLock::new();
    DIR.get_or_init(|| {
        let d = std::env::temp_dir().join(format!("gapsim-fuzz-{}", std::process::id()));
        std::fs::create_dir_all(&d).unwrap();
        d
    })
}

/// One edit of a byte string, at `at` (taken modulo the length).
#[derive(Debug, Clone, Copy)]
pub struct ByteEdit {
    /// Where (modulo the length + 1).
    pub at: usize,
    /// 0 replace the byte, 1 delete `len` bytes, 2 insert `len` copies of `byte`,
    /// 3 truncate, 4 repeat the `len` bytes there.
    pub kind: u8,
    /// The byte written.
    pub byte: u8,
    /// How many bytes.
    pub len: usize,
}

impl Arbitrary for ByteEdit {
    type Parameters = ();
    type Strategy = BoxedStrategy<Self>;

    fn arbitrary_with(_: ()) -> Self::Strategy {
        (any::<usize>(), 0u8..5, any::<u8>(), 0usize..64)
            .prop_map(|(at, kind, byte, len)| ByteEdit {
                at,
                kind,
                byte,
                len,
            })
            .boxed()
    }
}

/// `seed` with `edits` applied in order.
pub fn mutate_bytes(seed: &[u8], edits: &[ByteEdit]) -> Vec<u8> {
    let mut out = seed.to_vec();
    for e in edits {
        let at = e.at % (out.len() + 1);
        let end = (at + e.len).min(out.len());
        match e.kind {
            0 if at < out.len() => out[at] = e.byte,
            1 => {
                out.drain(at..end);
            }
            2 => {
                out.splice(at..at, std::iter::repeat_n(e.byte, e.len));
            }
            3 => out.truncate(at),
            4 => {
                let span = out[at..end].to_vec();
                out.splice(at..at, span);
            }
            _ => out.push(e.byte),
        }
    }
    out
}

/// One edit of a JSON document, at its `node`-th node (depth first, modulo the count).
#[derive(Debug, Clone, Copy)]
pub struct JsonEdit {
    /// Which node (modulo the number of nodes).
    pub leaf: usize,
    /// 0 replace by an extreme value, 1 remove, 2 empty (an array or object; others become
    /// `[]`), 3 double an array (its elements repeated), 4 scale a number by 1e6 or negate it.
    pub kind: u8,
    /// Which extreme value (modulo their number).
    pub value: u8,
}

impl Arbitrary for JsonEdit {
    type Parameters = ();
    type Strategy = BoxedStrategy<Self>;

    fn arbitrary_with(_: ()) -> Self::Strategy {
        (any::<usize>(), 0u8..5, any::<u8>())
            .prop_map(|(leaf, kind, value)| JsonEdit { leaf, kind, value })
            .boxed()
    }
}

/// One to four JSON edits.
pub fn json_mutation() -> impl Strategy<Value = Vec<JsonEdit>> {
    prop::collection::vec(any::<JsonEdit>(), 1..5)
}

/// Values that parsers get wrong: nulls, wrong types, signs, huge and tiny numbers.
fn extreme(i: u8) -> Value {
    let all = [
        Value::Null,
        Value::Bool(true),
        serde_json::json!(0),
        serde_json::json!(-1),
        serde_json::json!(1),
        serde_json::json!(-1e308),
        serde_json::json!(1e308),
        serde_json::json!(1e-310),
        serde_json::json!(u64::MAX),
        serde_json::json!(i64::MIN),
        serde_json::json!(4_294_967_296u64),
        serde_json::json!(0.5),
        serde_json::json!(""),
        serde_json::json!("x"),
        serde_json::json!([]),
        serde_json::json!({}),
        serde_json::json!([[]]),
    ];
    all[i as usize % all.len()].clone()
}

/// JSON pointers of every node of `v`, depth first (the root is "").
fn pointers(v: &Value, at: &mut String, out: &mut Vec<String>) {
    out.push(at.clone());
    let len = at.len();
    match v {
        Value::Array(a) => {
            for (i, x) in a.iter().enumerate() {
                at.push('/');
                at.push_str(&i.to_string());
                pointers(x, at, out);
                at.truncate(len);
            }
        }
        Value::Object(o) => {
            for (k, x) in o {
                at.push('/');
                at.push_str(&k.replace('~', "~0").replace('/', "~1"));
                pointers(x, at, out);
                at.truncate(len);
            }
        }
        _ => {}
    }
}

/// `seed` (a JSON document; returned unchanged when it is not one) with `edits` applied.
pub fn mutate_json(seed: &[u8], edits: &[JsonEdit]) -> Vec<u8> {
    let Ok(mut doc) = serde_json::from_slice::<Value>(seed) else {
        return seed.to_vec();
    };
    for e in edits {
        let mut all = Vec::new();
        pointers(&doc, &mut String::new(), &mut all);
        let at = &all[e.leaf % all.len()];
        if e.kind == 1 && !at.is_empty() {
            let (parent, key) = at
                .rsplit_once('/')
                .expect("a non-root pointer has a parent");
            match doc.pointer_mut(parent) {
                Some(Value::Object(o)) => {
                    o.remove(&key.replace("~1", "/").replace("~0", "~"));
                }
                Some(Value::Array(a)) => {
                    if let Ok(i) = key.parse::<usize>() {
                        if i < a.len() {
                            a.remove(i);
                        }
                    }
                }
                _ => {}
            }
            continue;
        }
        let Some(node) = doc.pointer_mut(at) else {
            continue;
        };
        match e.kind {
            2 => match node {
                Value::Array(a) => a.clear(),
                Value::Object(o) => o.clear(),
                other => *other = Value::Array(Vec::new()),
            },
            3 => {
                if let Value::Array(a) = node {
                    let copy = a.clone();
                    a.extend(copy);
                } else {
                    *node = extreme(e.value);
                }
            }
            4 => {
                if let Some(x) = node.as_f64() {
                    let y = if e.value % 2 == 0 { x * 1e6 } else { -x };
                    *node = serde_json::json!(y);
                } else {
                    *node = extreme(e.value);
                }
            }
            _ => *node = extreme(e.value),
        }
    }
    serde_json::to_vec(&doc).expect("a JSON value serialises")
}

/// A safetensors file with its JSON header edited: the header itself (tensor names, dtypes,
/// shapes, offsets), or with `metadata` the JSON documents held as strings in its
/// `__metadata__` (gapsim's own headers). Returned unchanged when `bytes` has no header.
pub fn mutate_safetensors(bytes: &[u8], edits: &[JsonEdit], metadata: bool) -> Vec<u8> {
    let Some(n) = bytes
        .get(..8)
        .map(|b| u64::from_le_bytes(b.try_into().expect("8 bytes")) as usize)
    else {
        return bytes.to_vec();
    };
    let Some(header) = bytes.get(8..8usize.saturating_add(n)) else {
        return bytes.to_vec();
    };
    let edited = if metadata {
        let Ok(mut v) = serde_json::from_slice::<Value>(header) else {
            return bytes.to_vec();
        };
        if let Some(Value::Object(m)) = v.get_mut("__metadata__") {
            for text in m.values_mut() {
                if let Value::String(t) = text {
                    let out = mutate_json(t.as_bytes(), edits);
                    *t = String::from_utf8(out).expect("JSON is UTF-8");
                }
            }
        }
        serde_json::to_vec(&v).expect("a JSON value serialises")
    } else {
        mutate_json(header, edits)
    };
    let mut out = (edited.len() as u64).to_le_bytes().to_vec();
    out.extend_from_slice(&edited);
    out.extend_from_slice(&bytes[8 + n..]);
    out
}
