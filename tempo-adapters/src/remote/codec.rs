//! msgpack-numpy over [`rmpv::Value`]: ndarrays and numpy scalars as openpi's `msgpack_numpy` writes
//! and reads them.
//!
//! An ndarray is a map with **bin** keys `__ndarray__` (true), `data` (C-order bytes), `dtype` (numpy's
//! `dtype.str`, e.g. `<f4`) and `shape` (ints); a numpy scalar is `{__npgeneric__: true, data: value,
//! dtype}`. As in the reference decoder, a map whose `__ndarray__` key is a str is not an array.

use rmpv::Value;

/// The element type of an ndarray, from numpy's `dtype.str` (byte order kept apart).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
#[non_exhaustive]
pub enum Dtype {
    /// `|b1`.
    Bool,
    /// `|u1`.
    U8,
    /// `|i1`.
    I8,
    /// `u2`.
    U16,
    /// `i2`.
    I16,
    /// `u4`.
    U32,
    /// `i4`.
    I32,
    /// `u8`.
    U64,
    /// `i8`.
    I64,
    /// `f2` (half precision).
    F16,
    /// `f4`.
    F32,
    /// `f8`.
    F64,
}

impl Dtype {
    /// Parses numpy's `dtype.str` (`<f4`, `|u1`, `>i8`, `=f8`, ...) into the type and whether it is
    /// big-endian; `None` for anything else (strings, objects, complex numbers).
    pub fn parse(s: &str) -> Option<(Dtype, bool)> {
        let (order, code) = s.split_at_checked(1)?;
        let big = match order {
            "<" | "|" | "=" => false,
            ">" => true,
            _ => return None,
        };
        let dtype = match code {
            "b1" => Dtype::Bool,
            "u1" => Dtype::U8,
            "i1" => Dtype::I8,
            "u2" => Dtype::U16,
            "i2" => Dtype::I16,
            "u4" => Dtype::U32,
            "i4" => Dtype::I32,
            "u8" => Dtype::U64,
            "i8" => Dtype::I64,
            "f2" => Dtype::F16,
            "f4" => Dtype::F32,
            "f8" => Dtype::F64,
            _ => return None,
        };
        Some((dtype, big))
    }

    /// Bytes per element.
    pub fn size(self) -> usize {
        match self {
            Dtype::Bool | Dtype::U8 | Dtype::I8 => 1,
            Dtype::U16 | Dtype::I16 | Dtype::F16 => 2,
            Dtype::U32 | Dtype::I32 | Dtype::F32 => 4,
            Dtype::U64 | Dtype::I64 | Dtype::F64 => 8,
        }
    }
}

/// A decoded ndarray: its type, shape and raw C-order bytes.
#[derive(Debug, Clone, PartialEq)]
pub struct NdArray {
    /// The element type.
    pub dtype: Dtype,
    /// Whether the bytes are big-endian.
    pub big_endian: bool,
    /// The shape (`[]` for a 0-d array).
    pub shape: Vec<usize>,
    /// `shape.product() * dtype.size()` bytes.
    pub data: Vec<u8>,
}

impl NdArray {
    /// Number of elements.
    pub fn len(&self) -> usize {
        self.shape.iter().product()
    }

    /// Whether the array holds no element.
    pub fn is_empty(&self) -> bool {
        self.len() == 0
    }

    /// The values as `f32` (every numeric dtype; booleans are 0 or 1).
    pub fn to_f32(&self) -> Vec<f32> {
        let n = self.dtype.size();
        self.data.chunks_exact(n).map(|b| element_f64(self.dtype, self.big_endian, b) as f32).collect()
    }

    /// The values as bytes, for `|u1` arrays (images) only.
    pub fn to_u8(&self) -> Result<Vec<u8>, String> {
        if self.dtype == Dtype::U8 {
            Ok(self.data.clone())
        } else {
            Err(format!("is {:?}, not uint8 (`|u1`): send images as uint8", self.dtype))
        }
    }
}

/// One element's value; `b` holds exactly `dtype.size()` bytes.
fn element_f64(dtype: Dtype, big: bool, b: &[u8]) -> f64 {
    fn arr<const N: usize>(b: &[u8], big: bool) -> [u8; N] {
        let mut a = [0u8; N];
        a.copy_from_slice(&b[..N]);
        if big {
            a.reverse();
        }
        a
    }
    match dtype {
        Dtype::Bool => f64::from(u8::from(b[0] != 0)),
        Dtype::U8 => f64::from(b[0]),
        Dtype::I8 => f64::from(b[0] as i8),
        Dtype::U16 => f64::from(u16::from_le_bytes(arr(b, big))),
        Dtype::I16 => f64::from(i16::from_le_bytes(arr(b, big))),
        Dtype::U32 => f64::from(u32::from_le_bytes(arr(b, big))),
        Dtype::I32 => f64::from(i32::from_le_bytes(arr(b, big))),
        Dtype::U64 => u64::from_le_bytes(arr(b, big)) as f64,
        Dtype::I64 => i64::from_le_bytes(arr(b, big)) as f64,
        Dtype::F16 => f64::from(f16_to_f32(u16::from_le_bytes(arr(b, big)))),
        Dtype::F32 => f64::from(f32::from_le_bytes(arr(b, big))),
        Dtype::F64 => f64::from_le_bytes(arr(b, big)),
    }
}

/// IEEE half precision to single precision.
fn f16_to_f32(h: u16) -> f32 {
    let sign = if h & 0x8000 != 0 { -1.0 } else { 1.0 };
    let exp = i32::from((h >> 10) & 0x1f);
    let frac = f32::from(h & 0x3ff);
    match exp {
        0 => sign * frac * 2f32.powi(-24),
        31 if frac == 0.0 => sign * f32::INFINITY,
        31 => f32::NAN,
        _ => sign * (1.0 + frac / 1024.0) * 2f32.powi(exp - 15),
    }
}

/// The ndarray map of `dtype` (numpy's `dtype.str`), `shape` and C-order `data`, keys in the order
/// openpi writes them.
pub fn ndarray_value(dtype: &str, shape: &[usize], data: Vec<u8>) -> Value {
    Value::Map(vec![
        (Value::Binary(b"__ndarray__".to_vec()), Value::Boolean(true)),
        (Value::Binary(b"data".to_vec()), Value::Binary(data)),
        (Value::Binary(b"dtype".to_vec()), Value::from(dtype)),
        (
            Value::Binary(b"shape".to_vec()),
            Value::Array(shape.iter().map(|&n| Value::from(n as u64)).collect()),
        ),
    ])
}

/// A little-endian float32 ndarray (`<f4`) of `shape`.
///
/// # Panics
/// When `values.len()` is not the product of `shape` (a programmer error).
pub fn f32_array(values: &[f32], shape: &[usize]) -> Value {
    assert_eq!(values.len(), shape.iter().product::<usize>(), "f32_array: values do not fill the shape");
    ndarray_value("<f4", shape, values.iter().flat_map(|v| v.to_le_bytes()).collect())
}

/// A uint8 ndarray (`|u1`) of `shape`.
///
/// # Panics
/// When `values.len()` is not the product of `shape` (a programmer error).
pub fn u8_array(values: Vec<u8>, shape: &[usize]) -> Value {
    assert_eq!(values.len(), shape.iter().product::<usize>(), "u8_array: values do not fill the shape");
    ndarray_value("|u1", shape, values)
}

/// The value under the **bin** key `key` of a map.
fn bin_key<'a>(entries: &'a [(Value, Value)], key: &[u8]) -> Option<&'a Value> {
    entries.iter().find(|(k, _)| matches!(k, Value::Binary(b) if b == key)).map(|(_, v)| v)
}

/// The value under the **str** key `key` of `map`; `None` when `map` is not a map or lacks it.
pub fn get<'a>(map: &'a Value, key: &str) -> Option<&'a Value> {
    match map {
        Value::Map(entries) => entries.iter().find(|(k, _)| k.as_str() == Some(key)).map(|(_, v)| v),
        _ => None,
    }
}

/// Decodes `v` as an ndarray: `Ok(None)` when it is not one (no bin `__ndarray__` key), `Err` with
/// what is wrong when it claims to be one but is malformed.
pub fn ndarray(v: &Value) -> Result<Option<NdArray>, String> {
    let Value::Map(entries) = v else { return Ok(None) };
    if bin_key(entries, b"__ndarray__").is_none() {
        return Ok(None);
    }
    let dtype_str = bin_key(entries, b"dtype").and_then(Value::as_str).ok_or("has no str `dtype`")?;
    let (dtype, big_endian) = Dtype::parse(dtype_str)
        .ok_or_else(|| format!("has dtype `{dtype_str}`, which is not a number type"))?;
    let data = match bin_key(entries, b"data") {
        Some(Value::Binary(b)) => b.clone(),
        _ => return Err("has no bin `data`".into()),
    };
    let shape = bin_key(entries, b"shape").and_then(Value::as_array).ok_or("has no `shape` list")?;
    let shape = shape
        .iter()
        .map(|d| d.as_u64().and_then(|n| usize::try_from(n).ok()))
        .collect::<Option<Vec<_>>>()
        .ok_or("has a `shape` entry that is not a non-negative int")?;
    let want = shape.iter().try_fold(dtype.size(), |acc, &d| acc.checked_mul(d));
    if want != Some(data.len()) {
        return Err(format!("of shape {shape:?} and dtype `{dtype_str}` carries {} data bytes", data.len()));
    }
    Ok(Some(NdArray { dtype, big_endian, shape, data }))
}

/// A numpy scalar's payload (`{__npgeneric__: true, data: value, dtype}`), or `v` itself.
fn scalar(v: &Value) -> &Value {
    match v {
        Value::Map(entries) if bin_key(entries, b"__npgeneric__").is_some() => {
            bin_key(entries, b"data").unwrap_or(&Value::Nil)
        }
        v => v,
    }
}

/// A plain msgpack number, a numpy scalar or a 1-element array, as `f64`.
pub fn scalar_f64(v: &Value) -> Option<f64> {
    if let Ok(Some(a)) = ndarray(v) {
        return (a.len() == 1).then(|| a.to_f32()[0] as f64);
    }
    scalar(v).as_f64()
}

/// A plain or numpy non-negative integer.
pub fn scalar_u64(v: &Value) -> Option<u64> {
    scalar(v).as_u64()
}

/// A plain or numpy boolean.
pub fn scalar_bool(v: &Value) -> Option<bool> {
    scalar(v).as_bool()
}

/// The msgpack bytes of `v`.
pub fn to_bytes(v: &Value) -> Vec<u8> {
    let mut out = Vec::new();
    // Writing into a Vec cannot fail: rmpv's only errors are the writer's.
    let _ = rmpv::encode::write_value(&mut out, v);
    out
}

/// Decodes one msgpack value from `bytes`, refusing trailing bytes.
pub fn from_bytes(bytes: &[u8]) -> Result<Value, String> {
    let mut rest = bytes;
    let v = rmpv::decode::read_value(&mut rest).map_err(|e| format!("is not msgpack ({e})"))?;
    if !rest.is_empty() {
        return Err(format!("has {} bytes after its msgpack value", rest.len()));
    }
    Ok(v)
}

/// A str-keyed map.
pub fn str_map(entries: Vec<(&str, Value)>) -> Value {
    Value::Map(entries.into_iter().map(|(k, v)| (Value::from(k), v)).collect())
}

#[cfg(test)]
mod tests {
    use super::*;

    fn hex(bytes: &[u8]) -> String {
        bytes.iter().map(|b| format!("{b:02x}")).collect()
    }

    #[test]
    fn the_openpi_example_is_reproduced_byte_for_byte() {
        let v = str_map(vec![("state", f32_array(&[1.0, 2.0], &[2]))]);
        assert_eq!(
            hex(&to_bytes(&v)),
            "81a5737461746584c40b5f5f6e6461727261795f5fc3c40464617461c4080000803f00000040c4056474797065a33c6634c40573686170659102"
        );
    }

    #[test]
    fn arrays_round_trip_and_every_float_dtype_reads_as_f32() {
        let v = from_bytes(&to_bytes(&f32_array(&[1.5, -2.0, 3.25, 0.0], &[2, 2]))).unwrap();
        let a = ndarray(&v).unwrap().unwrap();
        assert_eq!(
            (a.dtype, a.shape.clone(), a.to_f32()),
            (Dtype::F32, vec![2, 2], vec![1.5, -2.0, 3.25, 0.0])
        );
        let f8 = ndarray_value("<f8", &[2], [0.5f64, 4.0].iter().flat_map(|v| v.to_le_bytes()).collect());
        assert_eq!(ndarray(&f8).unwrap().unwrap().to_f32(), vec![0.5, 4.0]);
        let big = ndarray_value(">f4", &[1], 1.5f32.to_be_bytes().to_vec());
        assert_eq!(ndarray(&big).unwrap().unwrap().to_f32(), vec![1.5]);
        // 1.0, -2.0 and 0.5 in half precision.
        let f2 = ndarray_value("<f2", &[3], vec![0x00, 0x3c, 0x00, 0xc0, 0x00, 0x38]);
        assert_eq!(ndarray(&f2).unwrap().unwrap().to_f32(), vec![1.0, -2.0, 0.5]);
        let i8 = ndarray_value("<i8", &[], (-3i64).to_le_bytes().to_vec());
        assert_eq!(ndarray(&i8).unwrap().unwrap().to_f32(), vec![-3.0]);
        let img = ndarray(&u8_array(vec![1, 2, 3], &[1, 1, 3])).unwrap().unwrap();
        assert_eq!(img.to_u8().unwrap(), vec![1, 2, 3]);
        assert!(ndarray(&f8).unwrap().unwrap().to_u8().is_err());
    }

    #[test]
    fn a_str_keyed_ndarray_map_stays_a_map() {
        let v = Value::Map(vec![
            (Value::from("__ndarray__"), Value::Boolean(true)),
            (Value::from("data"), Value::Binary(vec![0; 4])),
            (Value::from("dtype"), Value::from("<f4")),
            (Value::from("shape"), Value::Array(vec![Value::from(1)])),
        ]);
        assert_eq!(ndarray(&v), Ok(None));
    }

    #[test]
    fn malformed_arrays_say_what_is_wrong() {
        let short = ndarray_value("<f4", &[3], vec![0; 8]);
        assert!(ndarray(&short).unwrap_err().contains("carries 8 data bytes"));
        let text = ndarray_value("<U3", &[1], vec![0; 12]);
        assert!(ndarray(&text).unwrap_err().contains("not a number type"));
        assert!(from_bytes(&[0x81]).unwrap_err().contains("is not msgpack"));
        assert!(from_bytes(&[0x80, 0x80]).unwrap_err().contains("1 bytes after"));
    }

    #[test]
    fn scalars_read_plain_and_numpy() {
        let np = Value::Map(vec![
            (Value::Binary(b"__npgeneric__".to_vec()), Value::Boolean(true)),
            (Value::Binary(b"data".to_vec()), Value::F64(12.5)),
            (Value::Binary(b"dtype".to_vec()), Value::from("<f4")),
        ]);
        assert_eq!(scalar_f64(&np), Some(12.5));
        assert_eq!(scalar_f64(&Value::F64(3.0)), Some(3.0));
        assert_eq!(scalar_f64(&Value::from(7)), Some(7.0));
        assert_eq!(scalar_u64(&Value::from(9u64)), Some(9));
        assert_eq!(scalar_bool(&Value::Boolean(true)), Some(true));
        assert_eq!(scalar_f64(&Value::from("x")), None);
        let m = str_map(vec![("a", Value::from(1))]);
        assert_eq!(get(&m, "a"), Some(&Value::from(1)));
        assert_eq!(get(&m, "b"), None);
    }
}
