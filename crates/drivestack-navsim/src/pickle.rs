//! A small pickle virtual machine for OpenScene log pickles: Python's pickle protocols 2–5 restricted to the
//! data types those files hold (None, bool, int, float, str, bytes, list, tuple, dict, set) plus numpy arrays
//! and numpy scalars.
//!
//! numpy arrays arrive in one of two shapes, both decoded to [`NdArray`]:
//! - protocol 5 (what numpy ≥ 1.16 writes with out-of-band-capable buffers, as in the fixture):
//!   `numpy.core.numeric._frombuffer(bytearray, dtype, shape, order)`;
//! - protocol ≤ 4 (`ndarray.__reduce__`): `numpy.core.multiarray._reconstruct(ndarray, (0,), b'b')` followed by
//!   `BUILD` with the state `(version, shape, dtype, is_fortran, raw bytes)`.
//!
//! Both `numpy.core.*` (numpy 1, as in the OpenScene logs) and `numpy._core.*` (numpy 2) names are accepted;
//! protocol ≤ 2 spells an empty `bytes` (the buffer of an empty array) as `__builtin__.bytes()`.
//!
//! dtypes are `numpy.dtype(code, align, copy)` objects whose `BUILD` state carries the byte order. Any other
//! global, or an opcode outside the implemented set, is an error that names it: nothing is ever executed.

use std::cell::RefCell;
use std::collections::BTreeMap;
use std::rc::Rc;
use thiserror::Error;

/// What went wrong while decoding a pickle.
#[derive(Debug, Error, Clone, PartialEq)]
pub enum PickleError {
    #[error("pickle ends early at byte {0}")]
    Truncated(usize),
    #[error("unsupported pickle opcode 0x{op:02x} at byte {pos}")]
    UnsupportedOpcode { op: u8, pos: usize },
    #[error("pickle refers to an unsupported global {0}")]
    UnsupportedGlobal(String),
    #[error("malformed pickle at byte {pos}: {message}")]
    Malformed { pos: usize, message: String },
}

/// A numpy dtype, as far as the readers need it.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct DType {
    /// numpy kind character: `f` float, `i` signed int, `u` unsigned int, `b` bool, `U` unicode, `S` bytes, `O`.
    pub kind: char,
    /// Bytes per element (for `U`: 4 × characters).
    pub itemsize: usize,
    /// Whether multi-byte elements are big-endian.
    pub big_endian: bool,
}

impl DType {
    fn parse(code: &str) -> Option<DType> {
        let (order, rest) = match code.chars().next()? {
            c @ ('<' | '>' | '=' | '|') => (Some(c), &code[1..]),
            _ => (None, code),
        };
        let kind = rest.chars().next()?;
        let n: usize = if rest.len() > 1 { rest[1..].parse().ok()? } else { 0 };
        let itemsize = match kind {
            'f' | 'i' | 'u' => n,
            'b' => 1,
            'U' => 4 * n,
            'S' => n,
            'O' => 8,
            _ => return None,
        };
        let big_endian = order == Some('>');
        Some(DType { kind, itemsize, big_endian })
    }
}

/// A decoded numpy array (C order after decoding).
#[derive(Debug, Clone, PartialEq)]
pub struct NdArray {
    pub shape: Vec<usize>,
    pub data: ArrayData,
}

/// The elements of an [`NdArray`], flattened in C order.
#[derive(Debug, Clone, PartialEq)]
pub enum ArrayData {
    F64(Vec<f64>),
    I64(Vec<i64>),
    Bool(Vec<bool>),
    Str(Vec<String>),
}

impl NdArray {
    pub fn len(&self) -> usize {
        self.shape.iter().product()
    }
    pub fn is_empty(&self) -> bool {
        self.len() == 0
    }
    /// The elements as f64 (ints and bools converted), `None` for strings.
    pub fn to_f64(&self) -> Option<Vec<f64>> {
        match &self.data {
            ArrayData::F64(v) => Some(v.clone()),
            ArrayData::I64(v) => Some(v.iter().map(|&x| x as f64).collect()),
            ArrayData::Bool(v) => Some(v.iter().map(|&b| if b { 1.0 } else { 0.0 }).collect()),
            ArrayData::Str(_) => None,
        }
    }

    fn decode(dtype: &DType, shape: Vec<usize>, fortran: bool, raw: &[u8], pos: usize) -> Result<NdArray, PickleError> {
        let n: usize = shape.iter().product();
        let bad = |m: String| PickleError::Malformed { pos, message: m };
        if raw.len() != n * dtype.itemsize {
            return Err(bad(format!(
                "array of shape {shape:?} and item size {} needs {} bytes, has {}",
                dtype.itemsize,
                n * dtype.itemsize,
                raw.len()
            )));
        }
        let chunks = raw.chunks_exact(dtype.itemsize.max(1));
        let word = |c: &[u8]| -> [u8; 8] {
            let mut b = [0u8; 8];
            let k = c.len().min(8);
            if dtype.big_endian {
                for (i, x) in c.iter().rev().take(k).enumerate() {
                    b[i] = *x;
                }
            } else {
                b[..k].copy_from_slice(&c[..k]);
            }
            b
        };
        let mut data = match (dtype.kind, dtype.itemsize) {
            ('f', 8) => ArrayData::F64(chunks.map(|c| f64::from_le_bytes(word(c))).collect()),
            ('f', 4) => ArrayData::F64(
                chunks.map(|c| f32::from_le_bytes(word(c)[..4].try_into().expect("4 bytes")) as f64).collect(),
            ),
            ('i', s @ (1 | 2 | 4 | 8)) => ArrayData::I64(
                chunks
                    .map(|c| {
                        let v = u64::from_le_bytes(word(c));
                        let shift = 64 - 8 * s as u32;
                        ((v << shift) as i64) >> shift
                    })
                    .collect(),
            ),
            ('u', 1 | 2 | 4 | 8) => ArrayData::I64(chunks.map(|c| u64::from_le_bytes(word(c)) as i64).collect()),
            ('b', 1) => ArrayData::Bool(raw.iter().map(|&b| b != 0).collect()),
            ('U', s) if s % 4 == 0 => {
                let mut out = Vec::with_capacity(n);
                for c in raw.chunks_exact(s.max(4)).take(n) {
                    let mut st = String::new();
                    for w in c.chunks_exact(4) {
                        let b: [u8; 4] = w.try_into().expect("4 bytes");
                        let cp = if dtype.big_endian { u32::from_be_bytes(b) } else { u32::from_le_bytes(b) };
                        if cp == 0 {
                            break;
                        }
                        st.push(char::from_u32(cp).ok_or_else(|| bad(format!("bad code point {cp}")))?);
                    }
                    out.push(st);
                }
                if s == 0 {
                    out = vec![String::new(); n];
                }
                ArrayData::Str(out)
            }
            ('S', s) => ArrayData::Str(
                raw.chunks(s.max(1))
                    .take(n)
                    .map(|c| String::from_utf8_lossy(c).trim_end_matches('\0').to_string())
                    .collect(),
            ),
            (k, s) => return Err(bad(format!("unsupported numpy dtype kind {k:?} size {s}"))),
        };
        if fortran && shape.len() > 1 {
            data = to_c_order(data, &shape);
        }
        Ok(NdArray { shape, data })
    }
}

fn to_c_order(data: ArrayData, shape: &[usize]) -> ArrayData {
    // Fortran index of the C-order element with multi-index idx.
    let n: usize = shape.iter().product();
    let perm: Vec<usize> = (0..n)
        .map(|c| {
            let mut rem = c;
            let mut idx = vec![0; shape.len()];
            for d in (0..shape.len()).rev() {
                idx[d] = rem % shape[d];
                rem /= shape[d];
            }
            let mut f = 0;
            let mut stride = 1;
            for d in 0..shape.len() {
                f += idx[d] * stride;
                stride *= shape[d];
            }
            f
        })
        .collect();
    fn pick<T: Clone>(v: Vec<T>, p: &[usize]) -> Vec<T> {
        p.iter().map(|&i| v[i].clone()).collect()
    }
    match data {
        ArrayData::F64(v) => ArrayData::F64(pick(v, &perm)),
        ArrayData::I64(v) => ArrayData::I64(pick(v, &perm)),
        ArrayData::Bool(v) => ArrayData::Bool(pick(v, &perm)),
        ArrayData::Str(v) => ArrayData::Str(pick(v, &perm)),
    }
}

/// A decoded Python value.
#[derive(Debug, Clone, PartialEq)]
pub enum Value {
    None,
    Bool(bool),
    Int(i64),
    Float(f64),
    Str(String),
    Bytes(Vec<u8>),
    List(Vec<Value>),
    Tuple(Vec<Value>),
    /// Keys in insertion order (Python dicts keep it).
    Dict(Vec<(Value, Value)>),
    Array(NdArray),
}

impl Value {
    /// Python's type name, for error messages.
    pub fn type_name(&self) -> &'static str {
        match self {
            Value::None => "None",
            Value::Bool(_) => "bool",
            Value::Int(_) => "int",
            Value::Float(_) => "float",
            Value::Str(_) => "str",
            Value::Bytes(_) => "bytes",
            Value::List(_) => "list",
            Value::Tuple(_) => "tuple",
            Value::Dict(_) => "dict",
            Value::Array(_) => "ndarray",
        }
    }
    /// The value of a string key of a dict.
    pub fn get(&self, key: &str) -> Option<&Value> {
        match self {
            Value::Dict(items) => items.iter().find(|(k, _)| matches!(k, Value::Str(s) if s == key)).map(|(_, v)| v),
            _ => None,
        }
    }
}

/// Internal value with shared, mutable containers (pickle's memo aliases objects that later opcodes mutate).
#[derive(Debug, Clone)]
enum V {
    Plain(Value),
    List(Rc<RefCell<Vec<V>>>),
    Tuple(Vec<V>),
    Dict(Rc<RefCell<Vec<(V, V)>>>),
    Global(String),
    DType(Rc<RefCell<DType>>),
    /// `_reconstruct`ed array waiting for its `BUILD` state.
    PendingArray(Rc<RefCell<Option<NdArray>>>),
    Mark,
}

impl V {
    /// The plain value, for the opcode at byte `pos` that hands it out (the position errors name).
    fn finish(&self, pos: usize) -> Result<Value, PickleError> {
        let malformed = |message: String| PickleError::Malformed { pos, message };
        Ok(match self {
            V::Plain(v) => v.clone(),
            V::List(l) => Value::List(l.borrow().iter().map(|v| v.finish(pos)).collect::<Result<_, _>>()?),
            V::Tuple(t) => Value::Tuple(t.iter().map(|v| v.finish(pos)).collect::<Result<_, _>>()?),
            V::Dict(d) => Value::Dict(
                d.borrow().iter().map(|(k, v)| Ok((k.finish(pos)?, v.finish(pos)?))).collect::<Result<_, _>>()?,
            ),
            V::PendingArray(a) => {
                Value::Array(a.borrow().clone().ok_or_else(|| malformed("numpy array without its state".into()))?)
            }
            V::Global(g) => return Err(malformed(format!("bare global {g} in the data"))),
            V::DType(_) => return Err(malformed("bare numpy dtype in the data".into())),
            V::Mark => return Err(malformed("unmatched MARK".into())),
        })
    }
    fn as_int(&self) -> Option<i64> {
        match self {
            V::Plain(Value::Int(i)) => Some(*i),
            V::Plain(Value::Bool(b)) => Some(*b as i64),
            _ => None,
        }
    }
    fn as_str(&self) -> Option<&str> {
        match self {
            V::Plain(Value::Str(s)) => Some(s),
            _ => None,
        }
    }
    fn as_bytes(&self) -> Option<Vec<u8>> {
        match self {
            V::Plain(Value::Bytes(b)) => Some(b.clone()),
            V::Plain(Value::Str(s)) => Some(s.chars().map(|c| c as u32 as u8).collect()),
            _ => None,
        }
    }
    fn shape(&self) -> Option<Vec<usize>> {
        match self {
            V::Tuple(t) => t.iter().map(|x| x.as_int().and_then(|i| usize::try_from(i).ok())).collect(),
            V::Plain(Value::Int(i)) => usize::try_from(*i).ok().map(|u| vec![u]),
            _ => None,
        }
    }
}

struct Reader<'a> {
    data: &'a [u8],
    pos: usize,
}

impl<'a> Reader<'a> {
    fn take(&mut self, n: usize) -> Result<&'a [u8], PickleError> {
        let end = self.pos.checked_add(n).filter(|&e| e <= self.data.len()).ok_or(PickleError::Truncated(self.pos))?;
        let s = &self.data[self.pos..end];
        self.pos = end;
        Ok(s)
    }
    fn u8(&mut self) -> Result<u8, PickleError> {
        Ok(self.take(1)?[0])
    }
    fn u16(&mut self) -> Result<u16, PickleError> {
        Ok(u16::from_le_bytes(self.take(2)?.try_into().expect("2 bytes")))
    }
    fn u32(&mut self) -> Result<u32, PickleError> {
        Ok(u32::from_le_bytes(self.take(4)?.try_into().expect("4 bytes")))
    }
    fn u64(&mut self) -> Result<u64, PickleError> {
        Ok(u64::from_le_bytes(self.take(8)?.try_into().expect("8 bytes")))
    }
    fn line(&mut self) -> Result<&'a str, PickleError> {
        let start = self.pos;
        let rel = self.data[start..].iter().position(|&b| b == b'\n').ok_or(PickleError::Truncated(start))?;
        self.pos = start + rel + 1;
        std::str::from_utf8(&self.data[start..start + rel])
            .map_err(|_| PickleError::Malformed { pos: start, message: "non-UTF-8 text line".into() })
    }
    fn len_usize(&self, n: u64) -> Result<usize, PickleError> {
        usize::try_from(n).ok().filter(|&n| n <= self.data.len()).ok_or(PickleError::Truncated(self.pos))
    }
}

fn utf8(b: &[u8], pos: usize) -> Result<String, PickleError> {
    String::from_utf8(b.to_vec()).map_err(|_| PickleError::Malformed { pos, message: "invalid UTF-8 string".into() })
}

/// Decodes a whole pickle into a [`Value`].
pub fn from_slice(data: &[u8]) -> Result<Value, PickleError> {
    let mut r = Reader { data, pos: 0 };
    let mut stack: Vec<V> = Vec::new();
    let mut memo: BTreeMap<u64, V> = BTreeMap::new();
    let malformed = |pos: usize, m: &str| PickleError::Malformed { pos, message: m.to_string() };
    loop {
        let pos = r.pos;
        let op = r.u8()?;
        let pop = |stack: &mut Vec<V>| stack.pop().ok_or_else(|| malformed(pos, "stack underflow"));
        let pop_mark = |stack: &mut Vec<V>| -> Result<Vec<V>, PickleError> {
            let m = stack.iter().rposition(|v| matches!(v, V::Mark)).ok_or_else(|| malformed(pos, "no MARK"))?;
            let items = stack.split_off(m + 1);
            stack.pop();
            Ok(items)
        };
        match op {
            0x80 => {
                let proto = r.u8()?;
                if proto > 5 {
                    return Err(malformed(pos, &format!("pickle protocol {proto} is newer than 5")));
                }
            }
            0x95 => {
                r.u64()?;
            }
            b'.' => {
                let top = pop(&mut stack)?;
                return top.finish(pos);
            }
            b'(' => stack.push(V::Mark),
            b'0' => {
                pop(&mut stack)?;
            }
            b'1' => {
                pop_mark(&mut stack)?;
            }
            b'2' => {
                let top = stack.last().cloned().ok_or_else(|| malformed(pos, "stack underflow"))?;
                stack.push(top);
            }
            b'N' => stack.push(V::Plain(Value::None)),
            0x88 => stack.push(V::Plain(Value::Bool(true))),
            0x89 => stack.push(V::Plain(Value::Bool(false))),
            b'I' => {
                let l = r.line()?;
                let v = match l {
                    "00" => Value::Bool(false),
                    "01" => Value::Bool(true),
                    _ => Value::Int(l.parse().map_err(|_| malformed(pos, "bad INT"))?),
                };
                stack.push(V::Plain(v));
            }
            b'L' => {
                let l = r.line()?.trim_end_matches('L');
                stack.push(V::Plain(Value::Int(l.parse().map_err(|_| malformed(pos, "bad LONG"))?)));
            }
            b'J' => stack.push(V::Plain(Value::Int(r.u32()? as i32 as i64))),
            b'K' => stack.push(V::Plain(Value::Int(r.u8()? as i64))),
            b'M' => stack.push(V::Plain(Value::Int(r.u16()? as i64))),
            0x8a | 0x8b => {
                let n = if op == 0x8a { r.u8()? as u64 } else { r.u32()? as u64 };
                let n = r.len_usize(n)?;
                let b = r.take(n)?;
                if n > 8 {
                    return Err(malformed(pos, "integer wider than 64 bits"));
                }
                let mut w = [0u8; 8];
                w[..n].copy_from_slice(b);
                let neg = n > 0 && b[n - 1] & 0x80 != 0;
                if neg {
                    for x in w.iter_mut().skip(n) {
                        *x = 0xff;
                    }
                }
                stack.push(V::Plain(Value::Int(i64::from_le_bytes(w))));
            }
            b'G' => stack.push(V::Plain(Value::Float(f64::from_be_bytes(r.take(8)?.try_into().expect("8 bytes"))))),
            b'F' => {
                let l = r.line()?;
                stack.push(V::Plain(Value::Float(l.parse().map_err(|_| malformed(pos, "bad FLOAT"))?)));
            }
            b'X' | 0x8c | 0x8d => {
                let n = match op {
                    b'X' => r.u32()? as u64,
                    0x8c => r.u8()? as u64,
                    _ => r.u64()?,
                };
                let n = r.len_usize(n)?;
                let s = utf8(r.take(n)?, pos)?;
                stack.push(V::Plain(Value::Str(s)));
            }
            b'T' | b'U' => {
                let n = if op == b'T' { r.u32()? as u64 } else { r.u8()? as u64 };
                let n = r.len_usize(n)?;
                let b = r.take(n)?;
                stack.push(V::Plain(Value::Str(b.iter().map(|&c| c as char).collect())));
            }
            b'C' | b'B' | 0x8e | 0x96 => {
                let n = match op {
                    b'C' => r.u8()? as u64,
                    b'B' => r.u32()? as u64,
                    _ => r.u64()?,
                };
                let n = r.len_usize(n)?;
                stack.push(V::Plain(Value::Bytes(r.take(n)?.to_vec())));
            }
            b']' => stack.push(V::List(Rc::new(RefCell::new(Vec::new())))),
            b'l' => {
                let items = pop_mark(&mut stack)?;
                stack.push(V::List(Rc::new(RefCell::new(items))));
            }
            b'a' | b'e' => {
                let items = if op == b'a' { vec![pop(&mut stack)?] } else { pop_mark(&mut stack)? };
                match stack.last() {
                    Some(V::List(l)) => l.borrow_mut().extend(items),
                    _ => return Err(malformed(pos, "APPEND to a non-list")),
                }
            }
            b')' => stack.push(V::Tuple(Vec::new())),
            b't' => {
                let items = pop_mark(&mut stack)?;
                stack.push(V::Tuple(items));
            }
            0x85..=0x87 => {
                let n = (op - 0x84) as usize;
                if stack.len() < n {
                    return Err(malformed(pos, "stack underflow"));
                }
                let items = stack.split_off(stack.len() - n);
                if items.iter().any(|v| matches!(v, V::Mark)) {
                    return Err(malformed(pos, "MARK inside a tuple"));
                }
                stack.push(V::Tuple(items));
            }
            b'}' => stack.push(V::Dict(Rc::new(RefCell::new(Vec::new())))),
            b'd' | b's' | b'u' => {
                let items = match op {
                    b'd' => pop_mark(&mut stack)?,
                    b's' => {
                        let v = pop(&mut stack)?;
                        let k = pop(&mut stack)?;
                        vec![k, v]
                    }
                    _ => pop_mark(&mut stack)?,
                };
                if items.len() % 2 != 0 {
                    return Err(malformed(pos, "odd number of dict items"));
                }
                let pairs: Vec<(V, V)> = items.chunks_exact(2).map(|c| (c[0].clone(), c[1].clone())).collect();
                if op == b'd' {
                    stack.push(V::Dict(Rc::new(RefCell::new(pairs))));
                } else {
                    match stack.last() {
                        Some(V::Dict(d)) => {
                            let mut d = d.borrow_mut();
                            for (k, v) in pairs {
                                let key = k.finish(pos)?;
                                if let Some(slot) =
                                    d.iter_mut().find(|(ek, _)| ek.finish(pos).ok().as_ref() == Some(&key))
                                {
                                    slot.1 = v;
                                } else {
                                    d.push((k, v));
                                }
                            }
                        }
                        _ => return Err(malformed(pos, "SETITEM on a non-dict")),
                    }
                }
            }
            0x8f => stack.push(V::List(Rc::new(RefCell::new(Vec::new())))),
            0x90 => {
                let items = pop_mark(&mut stack)?;
                match stack.last() {
                    Some(V::List(l)) => l.borrow_mut().extend(items),
                    _ => return Err(malformed(pos, "ADDITEMS to a non-set")),
                }
            }
            0x91 => {
                let items = pop_mark(&mut stack)?;
                stack.push(V::List(Rc::new(RefCell::new(items))));
            }
            b'c' => {
                let module = r.line()?.to_string();
                let name = r.line()?;
                stack.push(V::Global(format!("{module}.{name}")));
            }
            0x93 => {
                let name = pop(&mut stack)?;
                let module = pop(&mut stack)?;
                match (module.as_str(), name.as_str()) {
                    (Some(m), Some(n)) => stack.push(V::Global(format!("{m}.{n}"))),
                    _ => return Err(malformed(pos, "STACK_GLOBAL needs two strings")),
                }
            }
            b'R' | 0x81 => {
                let args = pop(&mut stack)?;
                let callable = pop(&mut stack)?;
                let v = reduce(&callable, &args, pos)?;
                stack.push(v);
            }
            b'b' => {
                let state = pop(&mut stack)?;
                let target = stack.last().ok_or_else(|| malformed(pos, "stack underflow"))?;
                build(target, &state, pos)?;
            }
            0x94 => {
                let top = stack.last().cloned().ok_or_else(|| malformed(pos, "stack underflow"))?;
                memo.insert(memo.len() as u64, top);
            }
            b'p' | b'q' | b'r' => {
                let idx = match op {
                    b'p' => r.line()?.parse().map_err(|_| malformed(pos, "bad PUT"))?,
                    b'q' => r.u8()? as u64,
                    _ => r.u32()? as u64,
                };
                let top = stack.last().cloned().ok_or_else(|| malformed(pos, "stack underflow"))?;
                memo.insert(idx, top);
            }
            b'g' | b'h' | b'j' => {
                let idx = match op {
                    b'g' => r.line()?.parse().map_err(|_| malformed(pos, "bad GET"))?,
                    b'h' => r.u8()? as u64,
                    _ => r.u32()? as u64,
                };
                let v = memo.get(&idx).cloned().ok_or_else(|| malformed(pos, &format!("memo {idx} is not set")))?;
                stack.push(v);
            }
            _ => return Err(PickleError::UnsupportedOpcode { op, pos }),
        }
    }
}

fn reduce(callable: &V, args: &V, pos: usize) -> Result<V, PickleError> {
    let bad = |m: &str| PickleError::Malformed { pos, message: m.to_string() };
    let name = match callable {
        V::Global(g) => g.as_str(),
        _ => return Err(bad("REDUCE of a non-global")),
    };
    let args: &[V] = match args {
        V::Tuple(t) => t,
        _ => return Err(bad("REDUCE arguments are not a tuple")),
    };
    match name {
        "numpy.dtype" => {
            let code = args.first().and_then(V::as_str).ok_or_else(|| bad("numpy.dtype needs a code"))?;
            let dt = DType::parse(code).ok_or_else(|| bad(&format!("unsupported numpy dtype {code:?}")))?;
            Ok(V::DType(Rc::new(RefCell::new(dt))))
        }
        "numpy.core.numeric._frombuffer" | "numpy._core.numeric._frombuffer" => {
            let [buf, dtype, shape, order] = args else {
                return Err(bad("_frombuffer needs 4 arguments"));
            };
            let raw = buf.as_bytes().ok_or_else(|| bad("_frombuffer buffer is not bytes"))?;
            let V::DType(dt) = dtype else {
                return Err(bad("_frombuffer dtype is not a numpy dtype"));
            };
            let shape = shape.shape().ok_or_else(|| bad("_frombuffer shape is not a tuple of ints"))?;
            let fortran = order.as_str() == Some("F");
            let a = NdArray::decode(&dt.borrow(), shape, fortran, &raw, pos)?;
            Ok(V::Plain(Value::Array(a)))
        }
        "numpy.core.multiarray._reconstruct" | "numpy._core.multiarray._reconstruct" => {
            Ok(V::PendingArray(Rc::new(RefCell::new(None))))
        }
        "numpy.core.multiarray.scalar" | "numpy._core.multiarray.scalar" => {
            let [dtype, raw] = args else {
                return Err(bad("numpy scalar needs 2 arguments"));
            };
            let V::DType(dt) = dtype else {
                return Err(bad("numpy scalar dtype is not a numpy dtype"));
            };
            let raw = raw.as_bytes().ok_or_else(|| bad("numpy scalar data is not bytes"))?;
            let a = NdArray::decode(&dt.borrow(), vec![], false, &raw, pos)?;
            Ok(V::Plain(match a.data {
                ArrayData::F64(v) => Value::Float(v[0]),
                ArrayData::I64(v) => Value::Int(v[0]),
                ArrayData::Bool(v) => Value::Bool(v[0]),
                ArrayData::Str(mut v) => Value::Str(v.remove(0)),
            }))
        }
        // Protocol ≤ 2 writes an empty `bytes` (e.g. the buffer of an empty array) as `bytes()`.
        "__builtin__.bytes" | "builtins.bytes" if args.is_empty() => Ok(V::Plain(Value::Bytes(Vec::new()))),
        "_codecs.encode" => {
            let s = args.first().and_then(V::as_str).ok_or_else(|| bad("_codecs.encode needs a string"))?;
            Ok(V::Plain(Value::Bytes(s.chars().map(|c| c as u32 as u8).collect())))
        }
        "builtins.set" | "builtins.frozenset" | "builtins.list" | "__builtin__.set" => match args.first() {
            Some(V::List(l)) => Ok(V::List(Rc::new(RefCell::new(l.borrow().clone())))),
            None => Ok(V::List(Rc::new(RefCell::new(Vec::new())))),
            _ => Err(bad("set() of a non-list")),
        },
        other => Err(PickleError::UnsupportedGlobal(other.to_string())),
    }
}

fn build(target: &V, state: &V, pos: usize) -> Result<(), PickleError> {
    let bad = |m: &str| PickleError::Malformed { pos, message: m.to_string() };
    match target {
        V::DType(dt) => {
            // (version, byteorder, subarray, names, fields, elsize, alignment, flags)
            if let V::Tuple(t) = state {
                if let Some(order) = t.get(1).and_then(V::as_str) {
                    dt.borrow_mut().big_endian = order == ">";
                }
                let mut d = dt.borrow_mut();
                if d.kind == 'U' || d.kind == 'S' {
                    if let Some(size) = t.get(5).and_then(V::as_int).filter(|&s| s > 0) {
                        d.itemsize = size as usize;
                    }
                }
            }
            Ok(())
        }
        V::PendingArray(slot) => {
            let V::Tuple(t) = state else {
                return Err(bad("ndarray state is not a tuple"));
            };
            let [_, shape, dtype, fortran, raw] = t.as_slice() else {
                return Err(bad("ndarray state needs 5 items"));
            };
            let shape = shape.shape().ok_or_else(|| bad("ndarray shape is not a tuple of ints"))?;
            let V::DType(dt) = dtype else {
                return Err(bad("ndarray dtype is not a numpy dtype"));
            };
            let fortran = fortran.as_int().unwrap_or(0) != 0;
            let raw = raw.as_bytes().ok_or_else(|| bad("ndarray data is not bytes (object arrays are unsupported)"))?;
            *slot.borrow_mut() = Some(NdArray::decode(&dt.borrow(), shape, fortran, &raw, pos)?);
            Ok(())
        }
        _ => Err(bad("BUILD on an object that is not a numpy array or dtype")),
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn decodes_basic_protocol2_values() {
        // pickle.dumps({'a': [1, -2, 3.5, None, True], 'b': ('x', b'\x00\x01')}, protocol=2) built by hand.
        let mut p = vec![0x80, 2, b'}', b'q', 0, b'(', b'X', 1, 0, 0, 0, b'a', b']', b'q', 1, b'('];
        p.extend([b'K', 1, b'J', 0xfe, 0xff, 0xff, 0xff, b'G']);
        p.extend(3.5f64.to_be_bytes());
        p.extend([b'N', 0x88, b'e', b'X', 1, 0, 0, 0, b'b', b'X', 1, 0, 0, 0, b'x', b'C', 2, 0, 1, 0x86, b'u', b'.']);
        let v = from_slice(&p).unwrap();
        assert_eq!(
            v.get("a"),
            Some(&Value::List(vec![Value::Int(1), Value::Int(-2), Value::Float(3.5), Value::None, Value::Bool(true)]))
        );
        assert_eq!(v.get("b"), Some(&Value::Tuple(vec![Value::Str("x".into()), Value::Bytes(vec![0, 1])])));
    }

    #[test]
    fn memo_aliases_see_later_mutation() {
        // l = []; d = {'x': l, 'y': l}: EMPTY_LIST MEMOIZE, APPENDS after, BINGET reads the filled list.
        let p = [
            0x80, 4, b'}', 0x94, b'(', 0x8c, 1, b'x', b']', 0x94, b'(', b'K', 7, b'e', 0x8c, 1, b'y', b'h', 1, b'u',
            b'.',
        ];
        let v = from_slice(&p).unwrap();
        assert_eq!(v.get("y"), Some(&Value::List(vec![Value::Int(7)])));
    }

    #[test]
    fn rejects_arbitrary_globals_and_truncation() {
        let p = b"\x80\x02cos\nsystem\nq\x00X\x02\x00\x00\x00lsq\x01\x85q\x02Rq\x03.";
        assert_eq!(from_slice(p), Err(PickleError::UnsupportedGlobal("os.system".into())));
        assert!(matches!(from_slice(&[0x80, 4, 0x8c, 10, b'a']), Err(PickleError::Truncated(_))));
        assert!(matches!(from_slice(&[0x80, 4, 0xff]), Err(PickleError::UnsupportedOpcode { op: 0xff, .. })));
    }

    /// What `pickle.dumps(np.array(...), protocol=4)` writes: `_reconstruct(ndarray, (0,), b'b')`, then `BUILD`
    /// with `(1, shape, dtype, is_fortran, raw)`, the dtype itself `dtype(code, False, True)` + `BUILD`.
    fn protocol4_array(code: &str, elsize: i8, shape: &[u8], raw: &[u8]) -> Vec<u8> {
        let s = |v: &mut Vec<u8>, t: &str| {
            v.push(0x8c);
            v.push(t.len() as u8);
            v.extend(t.as_bytes());
        };
        let mut p = vec![0x80, 4];
        s(&mut p, "numpy.core.multiarray");
        s(&mut p, "_reconstruct");
        p.push(0x93);
        s(&mut p, "numpy");
        s(&mut p, "ndarray");
        p.push(0x93);
        p.extend([b'K', 0, 0x85, b'C', 1, b'b', 0x87, b'R', b'(', b'K', 1, b'(']);
        for &d in shape {
            p.extend([b'K', d]);
        }
        p.push(b't');
        s(&mut p, "numpy");
        s(&mut p, "dtype");
        p.push(0x93);
        s(&mut p, code);
        p.extend([0x89, 0x88, 0x87, b'R', b'(', b'K', 3]);
        s(&mut p, "<");
        p.extend([b'N', b'N', b'N', b'J']);
        p.extend((elsize as i32).to_le_bytes());
        p.extend([b'J', 0xff, 0xff, 0xff, 0xff, b'K', 8, b't', b'b', 0x89, b'B']);
        p.extend((raw.len() as u32).to_le_bytes());
        p.extend(raw);
        p.extend([b't', b'b', b'.']);
        p
    }

    #[test]
    fn decodes_protocol4_numpy_arrays() {
        let raw: Vec<u8> = [1.5f64, 2.5, 3.5, 4.5, 5.5, 6.5].iter().flat_map(|v| v.to_le_bytes()).collect();
        let v = from_slice(&protocol4_array("f8", -1, &[2, 3], &raw)).unwrap();
        let Value::Array(a) = v else { panic!("{v:?}") };
        assert_eq!(a.shape, vec![2, 3]);
        assert_eq!(a.data, ArrayData::F64(vec![1.5, 2.5, 3.5, 4.5, 5.5, 6.5]));
        // numpy unicode `<U7`: 4 bytes per character, NUL padded.
        let mut raw = Vec::new();
        for w in ["vehicle", "barrier"] {
            for c in format!("{w:\0<7}").chars() {
                raw.extend((c as u32).to_le_bytes());
            }
        }
        let v = from_slice(&protocol4_array("U7", 28, &[2], &raw)).unwrap();
        let Value::Array(a) = v else { panic!("{v:?}") };
        assert_eq!(a.data, ArrayData::Str(vec!["vehicle".into(), "barrier".into()]));
        // Raw bytes that do not fill the shape are malformed, not a panic.
        let e = from_slice(&protocol4_array("f8", -1, &[4], &[0; 8])).unwrap_err();
        assert!(matches!(e, PickleError::Malformed { .. }), "{e}");
    }

    #[test]
    fn fortran_arrays_come_out_in_c_order() {
        let a = NdArray::decode(
            &DType { kind: 'i', itemsize: 8, big_endian: false },
            vec![2, 3],
            true,
            &[1i64, 4, 2, 5, 3, 6].iter().flat_map(|v| v.to_le_bytes()).collect::<Vec<u8>>(),
            0,
        )
        .unwrap();
        assert_eq!(a.data, ArrayData::I64(vec![1, 2, 3, 4, 5, 6]));
    }
}
