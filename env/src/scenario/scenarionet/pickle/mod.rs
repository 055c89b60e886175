//! A safe reader of the Python pickles ScenarioNet writes: not a general unpickler.
//!
//! A pickle is a program for a small stack machine that may import and call any Python
//! function, so reading one with a general unpickler runs whatever code the file names.
//! This reader runs only the data opcodes of protocols 2-4 (containers, strings, bytes,
//! numbers, the memo) and accepts only these globals:
//! - `numpy.core.multiarray._reconstruct` (or numpy 2's `numpy._core.multiarray`),
//!   `numpy.ndarray` and `numpy.dtype`: the numpy array reconstruction, for arrays of
//!   float64, float32, bool and integer dtypes; and `numpy.core.multiarray.scalar`, the
//!   same dtypes' scalars (`np.float64(1.5)`, which converters leave in lists and
//!   metadata), read as numbers;
//! - `collections.defaultdict` with `builtins.int`: read as a plain dict.
//!
//! Any other global (`os.system`, `builtins.eval`, ...) and any other opcode (`INST`,
//! `OBJ`, `NEWOBJ`, persistent ids, extension codes) is an error naming it and its byte
//! offset. Every length is checked against the bytes that remain before anything is
//! allocated, arrays must hold exactly the bytes their shape and dtype need, and turning
//! the machine's objects into a [`Value`] tree is bounded in depth and in size (shared
//! objects are copied, so the budget is a multiple of the input's length), so no input
//! makes the reader panic, loop or allocate without bound.

use std::collections::HashMap;
use thiserror::Error;

/// Deepest nesting of containers accepted.
const MAX_DEPTH: usize = 128;

/// A value read from a pickle.
#[derive(Debug, Clone, PartialEq)]
pub enum Value {
    /// `None`.
    None,
    /// `bool`.
    Bool(bool),
    /// `int` (within i64).
    Int(i64),
    /// `float`.
    Float(f64),
    /// `str`.
    Str(String),
    /// `bytes`.
    Bytes(Vec<u8>),
    /// `list`.
    List(Vec<Value>),
    /// `tuple`.
    Tuple(Vec<Value>),
    /// `set` or `frozenset`, in file order.
    Set(Vec<Value>),
    /// `dict` or `defaultdict`: (key, value) pairs in file order.
    Dict(Vec<(Value, Value)>),
    /// A numpy array.
    Array(Array),
}

/// A numpy array in C order.
#[derive(Debug, Clone, PartialEq)]
pub struct Array {
    /// Its shape.
    pub shape: Vec<usize>,
    /// Its elements, C order.
    pub data: ArrayData,
}

/// The elements of an array by dtype.
#[derive(Debug, Clone, PartialEq)]
pub enum ArrayData {
    /// `f8`.
    F64(Vec<f64>),
    /// `f4`.
    F32(Vec<f32>),
    /// `b1`.
    Bool(Vec<bool>),
    /// `i1`..`i8`, `u1`..`u8` (unsigned values above `i64::MAX` are refused).
    Int(Vec<i64>),
}

impl ArrayData {
    /// Number of elements.
    pub fn len(&self) -> usize {
        match self {
            Self::F64(v) => v.len(),
            Self::F32(v) => v.len(),
            Self::Bool(v) => v.len(),
            Self::Int(v) => v.len(),
        }
    }

    /// True when the array has no elements.
    pub fn is_empty(&self) -> bool {
        self.len() == 0
    }

    /// Element `i` as f64 (bools as 0 / 1); `None` past the end.
    pub fn get_f64(&self, i: usize) -> Option<f64> {
        match self {
            Self::F64(v) => v.get(i).copied(),
            Self::F32(v) => v.get(i).map(|&x| x as f64),
            Self::Bool(v) => v.get(i).map(|&x| if x { 1.0 } else { 0.0 }),
            Self::Int(v) => v.get(i).map(|&x| x as f64),
        }
    }
}

/// Why a pickle was refused.
#[derive(Debug, Clone, PartialEq, Error)]
pub enum PickleError {
    /// The input ends inside an opcode or before `STOP`.
    #[error("truncated pickle: {what} at byte {offset}")]
    Truncated {
        /// Byte offset.
        offset: usize,
        /// What was being read.
        what: &'static str,
    },
    /// An opcode this reader does not run.
    #[error("opcode 0x{code:02x}{name} at byte {offset} is not accepted (only data opcodes of protocols 2-4)")]
    Opcode {
        /// Byte offset.
        offset: usize,
        /// The opcode byte.
        code: u8,
        /// Its pickle name, with a leading space, when known.
        name: String,
    },
    /// A global not on the list.
    #[error("global `{module}.{name}` at byte {offset} is refused (only numpy array reconstruction and collections.defaultdict are accepted)")]
    Global {
        /// Byte offset.
        offset: usize,
        /// Module.
        module: String,
        /// Name.
        name: String,
    },
    /// The opcodes do not build a valid value.
    #[error("malformed pickle at byte {offset}: {message}")]
    Malformed {
        /// Byte offset.
        offset: usize,
        /// What is wrong.
        message: String,
    },
}

/// The accepted globals.
#[derive(Debug, Clone, Copy, PartialEq)]
enum Global {
    Reconstruct,
    Scalar,
    NdArray,
    Dtype,
    DefaultDict,
    Int,
}

/// Element type and byte order of a dtype.
#[derive(Debug, Clone, Copy, PartialEq)]
struct Dtype {
    kind: u8,
    size: usize,
    big_endian: bool,
}

/// An object of the machine; containers refer to others by index.
#[derive(Debug)]
enum Obj {
    None,
    Bool(bool),
    Int(i64),
    Float(f64),
    Str(String),
    Bytes(Vec<u8>),
    List(Vec<usize>),
    Tuple(Vec<usize>),
    Set(Vec<usize>),
    Dict(Vec<(usize, usize)>),
    Global(Global),
    Dtype(Dtype),
    /// An array allocated by `_reconstruct`, filled by `BUILD`.
    Array(Option<Array>),
}

/// Reads a pickle into a [`Value`].
pub fn parse(bytes: &[u8]) -> Result<Value, PickleError> {
    let mut m = Machine {
        input: bytes,
        pos: 0,
        objs: Vec::new(),
        stack: Vec::new(),
        marks: Vec::new(),
        memo: HashMap::new(),
    };
    let root = m.run()?;
    // Shared objects are copied into the tree: bound the copies by the input's size.
    let mut budget = bytes.len().saturating_mul(8).saturating_add(1 << 16);
    m.value(root, 0, &mut budget)
}

struct Machine<'a> {
    input: &'a [u8],
    pos: usize,
    objs: Vec<Obj>,
    stack: Vec<usize>,
    marks: Vec<usize>,
    memo: HashMap<u32, usize>,
}

fn opcode_name(code: u8) -> &'static str {
    match code {
        b'c' => "GLOBAL",
        b'i' => "INST",
        b'o' => "OBJ",
        0x81 => "NEWOBJ",
        0x92 => "NEWOBJ_EX",
        b'P' => "PERSID",
        b'Q' => "BINPERSID",
        0x82..=0x84 => "EXT",
        b'I' => "INT",
        b'L' => "LONG",
        b'F' => "FLOAT",
        b'S' | b'T' | b'U' | b'V' => "STRING",
        0x96..=0x98 => "protocol 5 buffer",
        _ => "",
    }
}

impl Machine<'_> {
    fn malformed(&self, message: impl Into<String>) -> PickleError {
        PickleError::Malformed {
            offset: self.pos,
            message: message.into(),
        }
    }

    fn take(&mut self, n: usize, what: &'static str) -> Result<&[u8], PickleError> {
        if self.input.len() - self.pos < n {
            return Err(PickleError::Truncated {
                offset: self.pos,
                what,
            });
        }
        let s = &self.input[self.pos..self.pos + n];
        self.pos += n;
        Ok(s)
    }

    fn u8(&mut self, what: &'static str) -> Result<u8, PickleError> {
        Ok(self.take(1, what)?[0])
    }

    fn le(&mut self, n: usize, what: &'static str) -> Result<u64, PickleError> {
        let b = self.take(n, what)?;
        Ok(b.iter().rev().fold(0u64, |acc, &x| (acc << 8) | x as u64))
    }

    /// A length prefix of `n` bytes, checked against the remaining input.
    fn len_prefix(&mut self, n: usize, what: &'static str) -> Result<usize, PickleError> {
        let len = self.le(n, what)?;
        if len > (self.input.len() - self.pos) as u64 {
            return Err(PickleError::Truncated {
                offset: self.pos,
                what,
            });
        }
        Ok(len as usize)
    }

    fn push(&mut self, o: Obj) {
        self.objs.push(o);
        self.stack.push(self.objs.len() - 1);
    }

    fn pop(&mut self) -> Result<usize, PickleError> {
        let floor = self.marks.last().copied().unwrap_or(0);
        if self.stack.len() <= floor {
            return Err(self.malformed("stack underflow"));
        }
        Ok(self.stack.pop().expect("checked above"))
    }

    fn top(&self) -> Result<usize, PickleError> {
        let floor = self.marks.last().copied().unwrap_or(0);
        if self.stack.len() <= floor {
            return Err(self.malformed("stack underflow"));
        }
        Ok(*self.stack.last().expect("checked above"))
    }

    /// The items above the topmost mark, removing them and the mark.
    fn pop_mark(&mut self) -> Result<Vec<usize>, PickleError> {
        let m = self
            .marks
            .pop()
            .ok_or_else(|| self.malformed("no MARK on the stack"))?;
        Ok(self.stack.split_off(m))
    }

    fn text(&mut self, n: usize, what: &'static str) -> Result<String, PickleError> {
        let len = self.len_prefix(n, what)?;
        let start = self.pos;
        let b = self.take(len, what)?;
        String::from_utf8(b.to_vec()).map_err(|_| PickleError::Malformed {
            offset: start,
            message: format!("{what} is not UTF-8"),
        })
    }

    fn bytes(&mut self, n: usize, what: &'static str) -> Result<Vec<u8>, PickleError> {
        let len = self.len_prefix(n, what)?;
        Ok(self.take(len, what)?.to_vec())
    }

    fn str_of(&self, id: usize) -> Option<&str> {
        match &self.objs[id] {
            Obj::Str(s) => Some(s),
            _ => None,
        }
    }

    fn global(&self, offset: usize, module: &str, name: &str) -> Result<Global, PickleError> {
        match (module, name) {
            ("numpy.core.multiarray" | "numpy._core.multiarray", "_reconstruct") => {
                Ok(Global::Reconstruct)
            }
            ("numpy.core.multiarray" | "numpy._core.multiarray", "scalar") => Ok(Global::Scalar),
            ("numpy", "ndarray") => Ok(Global::NdArray),
            ("numpy", "dtype") => Ok(Global::Dtype),
            ("collections", "defaultdict") => Ok(Global::DefaultDict),
            ("builtins" | "__builtin__", "int") => Ok(Global::Int),
            _ => Err(PickleError::Global {
                offset,
                module: module.to_owned(),
                name: name.to_owned(),
            }),
        }
    }

    fn run(&mut self) -> Result<usize, PickleError> {
        loop {
            let at = self.pos;
            let code = self.u8("opcode")?;
            match code {
                0x80 => {
                    let v = self.u8("protocol")?;
                    if v > 5 {
                        return Err(self.malformed(format!("unknown protocol {v}")));
                    }
                }
                0x95 => {
                    self.take(8, "frame length")?;
                }
                b'.' => {
                    let root = self.pop()?;
                    if !self.stack.is_empty() || !self.marks.is_empty() {
                        return Err(self.malformed("values left on the stack at STOP"));
                    }
                    return Ok(root);
                }
                b'(' => self.marks.push(self.stack.len()),
                b'}' => self.push(Obj::Dict(Vec::new())),
                b']' => self.push(Obj::List(Vec::new())),
                0x8f => self.push(Obj::Set(Vec::new())),
                b')' => self.push(Obj::Tuple(Vec::new())),
                b'N' => self.push(Obj::None),
                0x88 => self.push(Obj::Bool(true)),
                0x89 => self.push(Obj::Bool(false)),
                b'J' => {
                    let v = self.le(4, "BININT")? as u32 as i32;
                    self.push(Obj::Int(v as i64))
                }
                b'K' => {
                    let v = self.u8("BININT1")?;
                    self.push(Obj::Int(v as i64))
                }
                b'M' => {
                    let v = self.le(2, "BININT2")?;
                    self.push(Obj::Int(v as i64))
                }
                0x8a => {
                    let n = self.u8("LONG1 length")? as usize;
                    if n > 8 {
                        return Err(self.malformed("integer wider than 64 bits"));
                    }
                    let b = self.take(n, "LONG1")?;
                    let mut v: i64 =
                        b.iter().rev().fold(0u64, |acc, &x| (acc << 8) | x as u64) as i64;
                    if n > 0 && n < 8 && b[n - 1] & 0x80 != 0 {
                        v -= 1i64 << (8 * n);
                    }
                    self.push(Obj::Int(v))
                }
                b'G' => {
                    let b = self.take(8, "BINFLOAT")?;
                    let v = f64::from_be_bytes(b.try_into().expect("8 bytes"));
                    self.push(Obj::Float(v))
                }
                0x8c => {
                    let s = self.text(1, "SHORT_BINUNICODE")?;
                    self.push(Obj::Str(s))
                }
                b'X' => {
                    let s = self.text(4, "BINUNICODE")?;
                    self.push(Obj::Str(s))
                }
                0x8d => {
                    let s = self.text(8, "BINUNICODE8")?;
                    self.push(Obj::Str(s))
                }
                b'C' => {
                    let b = self.bytes(1, "SHORT_BINBYTES")?;
                    self.push(Obj::Bytes(b))
                }
                b'B' => {
                    let b = self.bytes(4, "BINBYTES")?;
                    self.push(Obj::Bytes(b))
                }
                0x8e => {
                    let b = self.bytes(8, "BINBYTES8")?;
                    self.push(Obj::Bytes(b))
                }
                b't' => {
                    let items = self.pop_mark()?;
                    self.push(Obj::Tuple(items))
                }
                0x85..=0x87 => {
                    let n = (code - 0x84) as usize;
                    let mut items = vec![0; n];
                    for slot in items.iter_mut().rev() {
                        *slot = self.pop()?;
                    }
                    self.push(Obj::Tuple(items))
                }
                0x91 => {
                    let items = self.pop_mark()?;
                    self.push(Obj::Set(items))
                }
                b'a' => {
                    let v = self.pop()?;
                    let l = self.top()?;
                    self.extend_list(l, vec![v])?
                }
                b'e' => {
                    let items = self.pop_mark()?;
                    let l = self.top()?;
                    self.extend_list(l, items)?
                }
                0x90 => {
                    let items = self.pop_mark()?;
                    let s = self.top()?;
                    match &mut self.objs[s] {
                        Obj::Set(v) => v.extend(items),
                        _ => return Err(self.malformed("ADDITEMS on a non-set")),
                    }
                }
                b's' => {
                    let v = self.pop()?;
                    let k = self.pop()?;
                    let d = self.top()?;
                    self.extend_dict(d, vec![k, v])?
                }
                b'u' => {
                    let items = self.pop_mark()?;
                    if items.len() % 2 != 0 {
                        return Err(self.malformed("SETITEMS with an odd number of items"));
                    }
                    let d = self.top()?;
                    self.extend_dict(d, items)?
                }
                0x94 => {
                    let v = self.top()?;
                    let k = self.memo.len() as u32;
                    self.memo.insert(k, v);
                }
                b'q' => {
                    let k = self.u8("BINPUT")? as u32;
                    let v = self.top()?;
                    self.memo.insert(k, v);
                }
                b'r' => {
                    let k = self.le(4, "LONG_BINPUT")? as u32;
                    let v = self.top()?;
                    self.memo.insert(k, v);
                }
                b'h' | b'j' => {
                    let k = if code == b'h' {
                        self.u8("BINGET")? as u32
                    } else {
                        self.le(4, "LONG_BINGET")? as u32
                    };
                    let v = *self
                        .memo
                        .get(&k)
                        .ok_or_else(|| self.malformed(format!("memo entry {k} not defined")))?;
                    self.stack.push(v)
                }
                b'0' => {
                    self.pop()?;
                }
                b'1' => {
                    self.pop_mark()?;
                }
                b'2' => {
                    let v = self.top()?;
                    self.stack.push(v)
                }
                0x93 => {
                    let name = self.pop()?;
                    let module = self.pop()?;
                    let (Some(module), Some(name)) = (self.str_of(module), self.str_of(name))
                    else {
                        return Err(self.malformed("STACK_GLOBAL needs two strings"));
                    };
                    let g = self.global(at, module, name)?;
                    self.push(Obj::Global(g))
                }
                b'c' => {
                    let module = self.line("GLOBAL module")?;
                    let name = self.line("GLOBAL name")?;
                    let g = self.global(at, &module, &name)?;
                    self.push(Obj::Global(g))
                }
                b'R' => {
                    let args = self.pop()?;
                    let f = self.pop()?;
                    let o = self.reduce(f, args)?;
                    self.push(o)
                }
                b'b' => {
                    let state = self.pop()?;
                    let target = self.top()?;
                    self.build(target, state)?
                }
                _ => {
                    let name = opcode_name(code);
                    return Err(PickleError::Opcode {
                        offset: at,
                        code,
                        name: if name.is_empty() {
                            String::new()
                        } else {
                            format!(" ({name})")
                        },
                    });
                }
            }
        }
    }

    /// A newline-terminated ASCII line (protocol 0-2 `GLOBAL` arguments).
    fn line(&mut self, what: &'static str) -> Result<String, PickleError> {
        let rest = &self.input[self.pos..];
        let n = rest
            .iter()
            .position(|&b| b == b'\n')
            .ok_or(PickleError::Truncated {
                offset: self.pos,
                what,
            })?;
        let s = String::from_utf8_lossy(&rest[..n]).into_owned();
        self.pos += n + 1;
        Ok(s)
    }

    fn extend_list(&mut self, l: usize, items: Vec<usize>) -> Result<(), PickleError> {
        match &mut self.objs[l] {
            Obj::List(v) => {
                v.extend(items);
                Ok(())
            }
            _ => Err(self.malformed("APPEND on a non-list")),
        }
    }

    fn extend_dict(&mut self, d: usize, items: Vec<usize>) -> Result<(), PickleError> {
        match &mut self.objs[d] {
            Obj::Dict(v) => {
                v.extend(items.chunks_exact(2).map(|kv| (kv[0], kv[1])));
                Ok(())
            }
            _ => Err(self.malformed("SETITEM on a non-dict")),
        }
    }

    fn tuple(&self, id: usize) -> Option<&[usize]> {
        match &self.objs[id] {
            Obj::Tuple(v) => Some(v),
            _ => None,
        }
    }

    fn reduce(&self, f: usize, args: usize) -> Result<Obj, PickleError> {
        let Obj::Global(g) = self.objs[f] else {
            return Err(self.malformed("REDUCE on a value that is not a callable global"));
        };
        let args = self
            .tuple(args)
            .ok_or_else(|| self.malformed("REDUCE arguments are not a tuple"))?;
        match g {
            Global::Reconstruct => match args {
                [cls, _, _] if matches!(self.objs[*cls], Obj::Global(Global::NdArray)) => {
                    Ok(Obj::Array(None))
                }
                _ => Err(self.malformed("_reconstruct expects (numpy.ndarray, shape, dtype)")),
            },
            Global::Scalar => match args {
                [dt, data] => match (&self.objs[*dt], &self.objs[*data]) {
                    (Obj::Dtype(dt), Obj::Bytes(raw)) => {
                        let a = self.decode(*dt, &[], raw, false)?;
                        Ok(match a.data {
                            ArrayData::F64(v) => Obj::Float(v[0]),
                            ArrayData::F32(v) => Obj::Float(v[0] as f64),
                            ArrayData::Bool(v) => Obj::Bool(v[0]),
                            ArrayData::Int(v) => Obj::Int(v[0]),
                        })
                    }
                    _ => Err(self.malformed("numpy scalar expects (dtype, bytes)")),
                },
                _ => Err(self.malformed("numpy scalar expects (dtype, bytes)")),
            },
            Global::Dtype => {
                let code = args
                    .first()
                    .and_then(|&c| self.str_of(c))
                    .ok_or_else(|| self.malformed("numpy.dtype expects a type code string"))?;
                let dt = match code {
                    "f8" => (b'f', 8),
                    "f4" => (b'f', 4),
                    "b1" => (b'b', 1),
                    "i1" | "i2" | "i4" | "i8" | "u1" | "u2" | "u4" | "u8" => {
                        (code.as_bytes()[0], (code.as_bytes()[1] - b'0') as usize)
                    }
                    other => {
                        return Err(self.malformed(format!(
                            "numpy dtype \"{other}\" is not accepted (f8, f4, b1, i1-i8, u1-u8)"
                        )))
                    }
                };
                Ok(Obj::Dtype(Dtype {
                    kind: dt.0,
                    size: dt.1,
                    big_endian: false,
                }))
            }
            Global::DefaultDict => match args {
                [] => Ok(Obj::Dict(Vec::new())),
                [f] if matches!(self.objs[*f], Obj::Global(Global::Int) | Obj::None) => {
                    Ok(Obj::Dict(Vec::new()))
                }
                _ => Err(self.malformed("defaultdict is accepted only with int as its factory")),
            },
            Global::NdArray | Global::Int => {
                Err(self.malformed("numpy.ndarray and int are accepted only as arguments"))
            }
        }
    }

    fn build(&mut self, target: usize, state: usize) -> Result<(), PickleError> {
        let st = self
            .tuple(state)
            .ok_or_else(|| self.malformed("BUILD state is not a tuple"))?
            .to_vec();
        match self.objs[target] {
            Obj::Dtype(mut dt) => {
                let order = st
                    .get(1)
                    .and_then(|&o| self.str_of(o))
                    .ok_or_else(|| self.malformed("dtype state without a byte order"))?;
                dt.big_endian = match order {
                    "<" | "|" | "=" => false,
                    ">" => true,
                    other => return Err(self.malformed(format!("dtype byte order \"{other}\""))),
                };
                if st.len() > 4
                    && !(matches!(self.objs[st[2]], Obj::None)
                        && matches!(self.objs[st[3]], Obj::None))
                {
                    return Err(self.malformed("structured numpy dtypes are not accepted"));
                }
                self.objs[target] = Obj::Dtype(dt);
                Ok(())
            }
            Obj::Array(None) => {
                let a = self.array(&st)?;
                self.objs[target] = Obj::Array(Some(a));
                Ok(())
            }
            _ => Err(self.malformed("BUILD on an object that is not a numpy array or dtype")),
        }
    }

    /// An array from `_reconstruct`'s BUILD state `(1, shape, dtype, fortran, data)`.
    fn array(&self, st: &[usize]) -> Result<Array, PickleError> {
        let [_, shape, dtype, fortran, data] = st else {
            return Err(
                self.malformed("array state is not (version, shape, dtype, fortran order, data)")
            );
        };
        let shape: Vec<usize> = self
            .tuple(*shape)
            .ok_or_else(|| self.malformed("array shape is not a tuple"))?
            .iter()
            .map(|&d| match self.objs[d] {
                Obj::Int(n) if n >= 0 => Ok(n as usize),
                _ => Err(self.malformed("array dimension is not a non-negative integer")),
            })
            .collect::<Result<_, _>>()?;
        let Obj::Dtype(dt) = self.objs[*dtype] else {
            return Err(self.malformed("array dtype is not a numpy dtype"));
        };
        let fortran = match self.objs[*fortran] {
            Obj::Bool(b) => b,
            _ => return Err(self.malformed("array fortran flag is not a bool")),
        };
        let Obj::Bytes(raw) = &self.objs[*data] else {
            return Err(self.malformed("array data is not bytes (object arrays are refused)"));
        };
        self.decode(dt, &shape, raw, fortran)
    }

    /// The elements of `raw` as an array of `shape` (a scalar for an empty shape).
    fn decode(
        &self,
        dt: Dtype,
        shape: &[usize],
        raw: &[u8],
        fortran: bool,
    ) -> Result<Array, PickleError> {
        let n = shape
            .iter()
            .try_fold(1usize, |a, &d| a.checked_mul(d))
            .ok_or_else(|| self.malformed("array shape overflows"))?;
        if n.checked_mul(dt.size) != Some(raw.len()) {
            return Err(self.malformed(format!(
                "array of shape {shape:?} and {}-byte elements needs {} bytes, found {}",
                dt.size,
                n.saturating_mul(dt.size),
                raw.len()
            )));
        }
        let word = |i: usize| -> u64 {
            let b = &raw[i * dt.size..(i + 1) * dt.size];
            if dt.big_endian {
                b.iter().fold(0u64, |acc, &x| (acc << 8) | x as u64)
            } else {
                b.iter().rev().fold(0u64, |acc, &x| (acc << 8) | x as u64)
            }
        };
        // Element order: C order index -> position in the file.
        let order: Vec<usize> = if fortran && shape.len() > 1 {
            fortran_to_c(shape)
        } else {
            (0..n).collect()
        };
        let data = match (dt.kind, dt.size) {
            (b'f', 8) => ArrayData::F64(order.iter().map(|&i| f64::from_bits(word(i))).collect()),
            (b'f', _) => ArrayData::F32(
                order
                    .iter()
                    .map(|&i| f32::from_bits(word(i) as u32))
                    .collect(),
            ),
            (b'b', _) => ArrayData::Bool(order.iter().map(|&i| word(i) != 0).collect()),
            (b'i', size) => ArrayData::Int(
                order
                    .iter()
                    .map(|&i| {
                        let shift = 64 - 8 * size as u32;
                        ((word(i) << shift) as i64) >> shift
                    })
                    .collect(),
            ),
            _ => ArrayData::Int(
                order
                    .iter()
                    .map(|&i| {
                        i64::try_from(word(i))
                            .map_err(|_| self.malformed("u8 array value above i64::MAX"))
                    })
                    .collect::<Result<_, _>>()?,
            ),
        };
        Ok(Array {
            shape: shape.to_vec(),
            data,
        })
    }

    fn value(&self, id: usize, depth: usize, budget: &mut usize) -> Result<Value, PickleError> {
        if depth > MAX_DEPTH {
            return Err(self.malformed(format!(
                "containers nested deeper than {MAX_DEPTH} (or a recursive container)"
            )));
        }
        let cost = match &self.objs[id] {
            Obj::Str(s) => 1 + s.len() / 8,
            Obj::Bytes(b) => 1 + b.len() / 8,
            Obj::Array(Some(a)) => 1 + a.data.len(),
            Obj::List(v) | Obj::Tuple(v) | Obj::Set(v) => 1 + v.len(),
            Obj::Dict(v) => 1 + 2 * v.len(),
            _ => 1,
        };
        *budget = budget.checked_sub(cost).ok_or_else(|| {
            self.malformed("shared objects expand beyond the size bound of the input")
        })?;
        let list = |v: &[usize], budget: &mut usize| -> Result<Vec<Value>, PickleError> {
            v.iter()
                .map(|&i| self.value(i, depth + 1, budget))
                .collect()
        };
        Ok(match &self.objs[id] {
            Obj::None => Value::None,
            Obj::Bool(b) => Value::Bool(*b),
            Obj::Int(i) => Value::Int(*i),
            Obj::Float(f) => Value::Float(*f),
            Obj::Str(s) => Value::Str(s.clone()),
            Obj::Bytes(b) => Value::Bytes(b.clone()),
            Obj::List(v) => Value::List(list(v, budget)?),
            Obj::Tuple(v) => Value::Tuple(list(v, budget)?),
            Obj::Set(v) => Value::Set(list(v, budget)?),
            Obj::Dict(v) => Value::Dict(
                v.iter()
                    .map(|&(k, x)| {
                        Ok((
                            self.value(k, depth + 1, budget)?,
                            self.value(x, depth + 1, budget)?,
                        ))
                    })
                    .collect::<Result<_, PickleError>>()?,
            ),
            Obj::Array(Some(a)) => Value::Array(a.clone()),
            Obj::Array(None) => return Err(self.malformed("numpy array without its data")),
            Obj::Global(_) | Obj::Dtype(_) => {
                return Err(self.malformed("a numpy dtype or global used as a value"))
            }
        })
    }
}

/// For each element in C order, its position in a Fortran-order buffer of `shape`.
fn fortran_to_c(shape: &[usize]) -> Vec<usize> {
    let n: usize = shape.iter().product();
    let mut f_strides = vec![1usize; shape.len()];
    for d in 1..shape.len() {
        f_strides[d] = f_strides[d - 1] * shape[d - 1];
    }
    let mut out = Vec::with_capacity(n);
    let mut idx = vec![0usize; shape.len()];
    for _ in 0..n {
        out.push(idx.iter().zip(&f_strides).map(|(i, s)| i * s).sum());
        for d in (0..shape.len()).rev() {
            idx[d] += 1;
            if idx[d] < shape[d] {
                break;
            }
            idx[d] = 0;
        }
    }
    out
}

#[cfg(test)]
mod tests;
