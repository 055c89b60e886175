//! The safe pickle reader on hand-made byte strings: each opcode and dtype, refused globals
//! and opcodes, truncated and inconsistent input, and arbitrary bytes (proptest).

use super::{parse, Array, ArrayData, PickleError, Value};
use proptest::prelude::*;

/// `PROTO 4`, `body`, `STOP`.
fn p4(body: &[u8]) -> Vec<u8> {
    let mut v = vec![0x80, 4];
    v.extend_from_slice(body);
    v.push(b'.');
    v
}

fn short_str(s: &str) -> Vec<u8> {
    let mut v = vec![0x8c, s.len() as u8];
    v.extend_from_slice(s.as_bytes());
    v
}

/// `STACK_GLOBAL module.name`.
fn global(module: &str, name: &str) -> Vec<u8> {
    let mut v = short_str(module);
    v.extend(short_str(name));
    v.push(0x93);
    v
}

/// A numpy array pickled as numpy does: `_reconstruct(ndarray, (0,), b'b')` + BUILD.
fn array(code: &str, order: &str, shape: &[u8], data: &[u8]) -> Vec<u8> {
    let mut v = global("numpy.core.multiarray", "_reconstruct");
    v.extend(global("numpy", "ndarray"));
    v.extend([b'K', 0, 0x85, b'C', 1, b'b', 0x87, b'R']);
    // state: (1, shape, dtype, False, data)
    v.extend([b'(', b'K', 1, b'(']);
    for &d in shape {
        v.extend([b'K', d]);
    }
    v.push(b't');
    v.extend(global("numpy", "dtype"));
    v.extend(short_str(code));
    v.extend([0x89, 0x88, 0x87, b'R']);
    v.extend([b'(', b'K', 3]);
    v.extend(short_str(order));
    v.extend([b'N', b'N', b'N', b'J']);
    v.extend((-1i32).to_le_bytes());
    v.push(b'J');
    v.extend((-1i32).to_le_bytes());
    v.extend([b'K', 0, b't', b'b']);
    v.push(0x89);
    v.push(b'B');
    v.extend((data.len() as u32).to_le_bytes());
    v.extend_from_slice(data);
    v.extend([b't', b'b']);
    v
}

#[test]
fn scalars() {
    assert_eq!(parse(&p4(b"N")), Ok(Value::None));
    assert_eq!(parse(&p4(&[0x88])), Ok(Value::Bool(true)));
    assert_eq!(parse(&p4(&[0x89])), Ok(Value::Bool(false)));
    assert_eq!(parse(&p4(&[b'K', 200])), Ok(Value::Int(200)));
    assert_eq!(parse(&p4(&[b'M', 0x10, 0x27])), Ok(Value::Int(10000)));
    let mut j = vec![b'J'];
    j.extend((-5i32).to_le_bytes());
    assert_eq!(parse(&p4(&j)), Ok(Value::Int(-5)));
    // LONG1: 2**40 and -1
    assert_eq!(
        parse(&p4(&[0x8a, 6, 0, 0, 0, 0, 0, 1])),
        Ok(Value::Int(1 << 40))
    );
    assert_eq!(parse(&p4(&[0x8a, 1, 0xff])), Ok(Value::Int(-1)));
    let mut g = vec![b'G'];
    g.extend(0.1f64.to_be_bytes());
    assert_eq!(parse(&p4(&g)), Ok(Value::Float(0.1)));
    assert_eq!(parse(&p4(&short_str("ego"))), Ok(Value::Str("ego".into())));
    let mut x = vec![b'X'];
    x.extend(3u32.to_le_bytes());
    x.extend(b"abc");
    assert_eq!(parse(&p4(&x)), Ok(Value::Str("abc".into())));
    assert_eq!(parse(&p4(&[b'C', 2, 1, 2])), Ok(Value::Bytes(vec![1, 2])));
    let mut b = vec![b'B'];
    b.extend(1u32.to_le_bytes());
    b.push(7);
    assert_eq!(parse(&p4(&b)), Ok(Value::Bytes(vec![7])));
    // FRAME is skipped
    let mut f = vec![0x95];
    f.extend(2u64.to_le_bytes());
    f.extend([b'K', 1]);
    assert_eq!(parse(&p4(&f)), Ok(Value::Int(1)));
}

#[test]
fn containers_and_memo() {
    // {"a": [1, 2], "b": (True,), "c": {3}, "d": ()}, the list memoized and fetched again
    let mut v = vec![b'}', 0x94, b'('];
    v.extend(short_str("a"));
    v.extend([b']', 0x94, b'(', b'K', 1, b'K', 2, b'e']);
    v.extend(short_str("b"));
    v.extend([0x88, 0x85]);
    v.extend(short_str("c"));
    v.extend([0x8f, b'(', b'K', 3, 0x90]);
    v.extend(short_str("d"));
    v.push(b')');
    v.extend(short_str("e"));
    v.extend([b'h', 1]); // the list again, with its items (appended after MEMOIZE)
    v.push(b'u');
    let list = Value::List(vec![Value::Int(1), Value::Int(2)]);
    let want = Value::Dict(vec![
        (Value::Str("a".into()), list.clone()),
        (
            Value::Str("b".into()),
            Value::Tuple(vec![Value::Bool(true)]),
        ),
        (Value::Str("c".into()), Value::Set(vec![Value::Int(3)])),
        (Value::Str("d".into()), Value::Tuple(vec![])),
        (Value::Str("e".into()), list),
    ]);
    assert_eq!(parse(&p4(&v)), Ok(want));
    // SETITEM, APPEND, TUPLE, TUPLE2, TUPLE3, BINPUT / LONG_BINGET, POP
    let mut w = vec![b'}', b'q', 7];
    w.extend(short_str("k"));
    w.extend([b']', b'K', 1, b'a', b's', b'(', b'K', 1, b't', b'0', b'0']);
    w.extend([
        b'j', 7, 0, 0, 0, b'K', 1, b'K', 2, 0x86, b'K', 3, b'K', 4, b'K', 5, 0x87,
    ]);
    w.extend([0x87]);
    let d = Value::Dict(vec![(
        Value::Str("k".into()),
        Value::List(vec![Value::Int(1)]),
    )]);
    assert_eq!(
        parse(&p4(&w)),
        Ok(Value::Tuple(vec![
            d,
            Value::Tuple(vec![Value::Int(1), Value::Int(2)]),
            Value::Tuple(vec![Value::Int(3), Value::Int(4), Value::Int(5)]),
        ]))
    );
}

#[test]
fn defaultdict_of_int_is_a_dict() {
    let mut v = global("collections", "defaultdict");
    v.extend(global("builtins", "int"));
    v.extend([0x85, b'R', b'(']);
    v.extend(short_str("VEHICLE"));
    v.extend([b'K', 4, b'u']);
    assert_eq!(
        parse(&p4(&v)),
        Ok(Value::Dict(vec![(
            Value::Str("VEHICLE".into()),
            Value::Int(4)
        )]))
    );
}

#[test]
fn arrays_of_each_dtype() {
    let f8: Vec<u8> = [1.5f64, -2.0, 3.25, 4.0]
        .iter()
        .flat_map(|x| x.to_le_bytes())
        .collect();
    assert_eq!(
        parse(&p4(&array("f8", "<", &[2, 2], &f8))),
        Ok(Value::Array(Array {
            shape: vec![2, 2],
            data: ArrayData::F64(vec![1.5, -2.0, 3.25, 4.0])
        }))
    );
    let f4: Vec<u8> = [0.5f32, 2.0].iter().flat_map(|x| x.to_le_bytes()).collect();
    assert_eq!(
        parse(&p4(&array("f4", "<", &[2], &f4))),
        Ok(Value::Array(Array {
            shape: vec![2],
            data: ArrayData::F32(vec![0.5, 2.0])
        }))
    );
    assert_eq!(
        parse(&p4(&array("b1", "|", &[3], &[1, 0, 1]))),
        Ok(Value::Array(Array {
            shape: vec![3],
            data: ArrayData::Bool(vec![true, false, true])
        }))
    );
    let i8: Vec<u8> = [-3i64, 9].iter().flat_map(|x| x.to_le_bytes()).collect();
    assert_eq!(
        parse(&p4(&array("i8", "<", &[2], &i8))),
        Ok(Value::Array(Array {
            shape: vec![2],
            data: ArrayData::Int(vec![-3, 9])
        }))
    );
    assert_eq!(
        parse(&p4(&array("i2", "<", &[1], &(-2i16).to_le_bytes()))),
        Ok(Value::Array(Array {
            shape: vec![1],
            data: ArrayData::Int(vec![-2])
        }))
    );
    assert_eq!(
        parse(&p4(&array("u1", "|", &[2], &[255, 1]))),
        Ok(Value::Array(Array {
            shape: vec![2],
            data: ArrayData::Int(vec![255, 1])
        }))
    );
    // big endian
    assert_eq!(
        parse(&p4(&array("f8", ">", &[1], &2.0f64.to_be_bytes()))),
        Ok(Value::Array(Array {
            shape: vec![1],
            data: ArrayData::F64(vec![2.0])
        }))
    );
    // an empty (0, 2) array
    assert_eq!(
        parse(&p4(&array("f8", "<", &[0, 2], &[]))),
        Ok(Value::Array(Array {
            shape: vec![0, 2],
            data: ArrayData::F64(vec![])
        }))
    );
}

#[test]
fn numpy_scalars_are_numbers() {
    // np.float64(2.5) and np.bool_(True): scalar(dtype, raw bytes)
    for (code, order, raw, want) in [
        ("f8", "<", 2.5f64.to_le_bytes().to_vec(), Value::Float(2.5)),
        ("b1", "|", vec![1], Value::Bool(true)),
        ("i4", "<", (-7i32).to_le_bytes().to_vec(), Value::Int(-7)),
    ] {
        let mut v = global("numpy._core.multiarray", "scalar");
        v.extend(global("numpy", "dtype"));
        v.extend(short_str(code));
        v.extend([0x89, 0x88, 0x87, b'R', b'(', b'K', 3]);
        v.extend(short_str(order));
        v.extend([b'N', b'N', b'N', b'K', 0, b'K', 0, b'K', 0, b't', b'b']);
        v.extend([b'C', raw.len() as u8]);
        v.extend(&raw);
        v.extend([0x86, b'R']);
        assert_eq!(parse(&p4(&v)), Ok(want));
    }
}

#[test]
fn wrong_shapes_and_dtypes_are_refused() {
    // 3 floats for a (2, 2) array
    let f8: Vec<u8> = [1.0f64, 2.0, 3.0]
        .iter()
        .flat_map(|x| x.to_le_bytes())
        .collect();
    let e = parse(&p4(&array("f8", "<", &[2, 2], &f8))).unwrap_err();
    assert!(e.to_string().contains("needs 32 bytes, found 24"), "{e}");
    let e = parse(&p4(&array("c16", "<", &[1], &[0; 16]))).unwrap_err();
    assert!(e.to_string().contains("dtype \"c16\""), "{e}");
    let e = parse(&p4(&array("O", "|", &[1], &[0; 8]))).unwrap_err();
    assert!(e.to_string().contains("dtype \"O\""), "{e}");
}

fn refused_global(module: &str, name: &str) -> PickleError {
    // module.name("echo pwned"): the call must never happen, the global is refused first
    let mut v = global(module, name);
    v.extend(short_str("echo pwned"));
    v.extend([0x85, b'R']);
    parse(&p4(&v)).unwrap_err()
}

#[test]
fn os_system_and_every_other_global_are_refused() {
    for (m, n) in [
        ("os", "system"),
        ("posix", "system"),
        ("nt", "system"),
        ("builtins", "eval"),
        ("builtins", "exec"),
        ("builtins", "getattr"),
        ("builtins", "__import__"),
        ("subprocess", "Popen"),
        ("numpy", "load"),
        ("numpy.core.multiarray", "_reconstructx"),
        ("collections", "OrderedDict"),
        ("functools", "partial"),
    ] {
        let e = refused_global(m, n);
        assert!(
            matches!(&e, PickleError::Global { module, name, .. } if module == m && name == n),
            "{m}.{n}: {e}"
        );
        assert!(e.to_string().contains(&format!("`{m}.{n}`")), "{e}");
    }
    // protocol 0-2 GLOBAL opcode too
    let mut v = b"cos\nsystem\n".to_vec();
    v.extend(short_str("ls"));
    v.extend([0x85, b'R']);
    let e = parse(&p4(&v)).unwrap_err();
    assert!(e.to_string().contains("`os.system`"), "{e}");
}

#[test]
fn code_running_opcodes_are_refused() {
    for (code, name) in [
        (b'i', "INST"),
        (b'o', "OBJ"),
        (0x81, "NEWOBJ"),
        (0x92, "NEWOBJ_EX"),
        (b'P', "PERSID"),
        (b'Q', "BINPERSID"),
        (0x82, "EXT"),
    ] {
        let e = parse(&p4(&[b'N', code])).unwrap_err();
        assert!(
            matches!(e, PickleError::Opcode { code: c, .. } if c == code),
            "{name}: {e}"
        );
        assert!(e.to_string().contains(name), "{e}");
    }
    // REDUCE on an accepted global used the wrong way
    let mut v = global("numpy", "ndarray");
    v.extend([b')', b'R']);
    assert!(parse(&p4(&v)).is_err());
    let mut v = global("collections", "defaultdict");
    v.extend(global("numpy", "dtype"));
    v.extend([0x85, b'R']);
    assert!(parse(&p4(&v)).is_err());
}

#[test]
fn truncated_and_inconsistent_input_is_an_error() {
    let whole = p4(&array("f8", "<", &[1], &1.0f64.to_le_bytes()));
    for n in 0..whole.len() {
        assert!(parse(&whole[..n]).is_err(), "prefix of {n} bytes accepted");
    }
    // a length beyond the input, before allocating
    let mut v = vec![0x80, 4, b'B'];
    v.extend(u32::MAX.to_le_bytes());
    assert!(matches!(
        parse(&v),
        Err(PickleError::Truncated {
            what: "BINBYTES",
            ..
        })
    ));
    let mut v = vec![0x80, 4, 0x8e];
    v.extend(u64::MAX.to_le_bytes());
    assert!(matches!(parse(&v), Err(PickleError::Truncated { .. })));
    // stack underflow, memo miss, items left at STOP, unbalanced mark
    assert!(parse(&p4(b"a")).is_err());
    assert!(parse(&p4(&[b'h', 3])).is_err());
    assert!(parse(&p4(b"NN")).is_err());
    assert!(parse(&p4(b"(N")).is_err());
    assert!(parse(&p4(&[b'K', 1, b'K', 2, b's'])).is_err());
    // invalid UTF-8
    assert!(parse(&p4(&[0x8c, 1, 0xff])).is_err());
    // a list containing itself
    assert!(parse(&p4(&[b']', 0x94, b'h', 0, b'a'])).is_err());
}

#[test]
fn shared_objects_cannot_expand_without_bound() {
    // l0 = [], l1 = [l0, l0], l2 = [l1, l1], ... : 2^40 leaves from a few hundred bytes
    let mut v = vec![b']', 0x94];
    for k in 0..40u8 {
        v.extend([b'0', b']', 0x94, b'(', b'h', k, b'h', k, b'e']);
    }
    let e = parse(&p4(&v)).unwrap_err();
    assert!(e.to_string().contains("size bound"), "{e}");
}

proptest! {
    #![proptest_config(ProptestConfig { cases: 2000, ..ProptestConfig::default() })]

    /// Arbitrary bytes never make the reader panic or hang.
    #[test]
    fn arbitrary_bytes_never_panic(bytes in proptest::collection::vec(any::<u8>(), 0..256)) {
        let _ = parse(&bytes);
    }

    /// Valid pickles with bytes changed or cut never make the reader panic.
    #[test]
    fn mutated_pickles_never_panic(
        edits in proptest::collection::vec((any::<usize>(), any::<u8>()), 1..6),
        cut in any::<usize>(),
    ) {
        let f8: Vec<u8> = [1.0f64, 2.0].iter().flat_map(|x| x.to_le_bytes()).collect();
        let mut v = vec![b'}', 0x94, b'('];
        v.extend(short_str("position"));
        v.extend(array("f8", "<", &[1, 2], &f8));
        v.extend(short_str("valid"));
        v.extend(array("b1", "|", &[2], &[1, 0]));
        v.push(b'u');
        let mut bytes = p4(&v);
        for (at, b) in edits {
            let n = bytes.len();
            bytes[at % n] = b;
        }
        let n = bytes.len();
        bytes.truncate(cut % (n + 1));
        let _ = parse(&bytes);
    }
}
