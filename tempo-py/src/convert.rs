//! Values across the boundary: JSON-like values (config sections, reports) both ways, keyword
//! overrides of a serde struct, and float32 arrays read through the buffer protocol (no conversion
//! when the array already is float32 and C-contiguous) or handed out as numpy arrays.

use pyo3::buffer::PyBuffer;
use pyo3::exceptions::PyTypeError;
use pyo3::prelude::*;
use pyo3::sync::PyOnceLock;
use pyo3::types::{PyBool, PyByteArray, PyDict, PyFloat, PyInt, PyList, PyString, PyTuple};
use serde::Serialize;
use serde::de::DeserializeOwned;
use serde_json::{Map, Value};
use tempo_core::{Error, Result};

use crate::error::IntoPy;

/// `v` as a JSON value, numbers as its JSON text writes them (an `f32` 0.9 stays 0.9, not
/// 0.899999976...; NaN is `null`).
pub fn to_json<T: Serialize>(v: &T, what: &str) -> Result<Value> {
    let text = serde_json::to_string(v).map_err(|e| Error::config(what, e.to_string()))?;
    serde_json::from_str(&text).map_err(|e| Error::config(what, e.to_string()))
}

/// `v` as Python objects, through [`to_json`].
pub fn to_py<'py, T: Serialize>(py: Python<'py>, v: &T, what: &str) -> PyResult<Bound<'py, PyAny>> {
    json_to_py(py, &to_json(v, what).py()?)
}

/// A JSON value as a Python object (`null` is `None`; numbers keep their integer or float kind).
pub fn json_to_py<'py>(py: Python<'py>, v: &Value) -> PyResult<Bound<'py, PyAny>> {
    Ok(match v {
        Value::Null => py.None().into_bound(py),
        Value::Bool(b) => PyBool::new(py, *b).to_owned().into_any(),
        Value::Number(n) => match (n.as_i64(), n.as_u64()) {
            (Some(i), _) => i.into_pyobject(py)?.into_any(),
            (None, Some(u)) => u.into_pyobject(py)?.into_any(),
            _ => n.as_f64().unwrap_or(f64::NAN).into_pyobject(py)?.into_any(),
        },
        Value::String(s) => PyString::new(py, s).into_any(),
        Value::Array(items) => {
            let list = PyList::empty(py);
            for item in items {
                list.append(json_to_py(py, item)?)?;
            }
            list.into_any()
        }
        Value::Object(map) => {
            let dict = PyDict::new(py);
            for (k, item) in map {
                dict.set_item(k, json_to_py(py, item)?)?;
            }
            dict.into_any()
        }
    })
}

/// A Python value (None, bool, int, float, str, list / tuple, dict with str keys) as JSON.
pub fn py_to_json(obj: &Bound<'_, PyAny>) -> PyResult<Value> {
    if obj.is_none() {
        return Ok(Value::Null);
    }
    if let Ok(b) = obj.cast::<PyBool>() {
        return Ok(Value::Bool(b.is_true()));
    }
    if obj.is_instance_of::<PyInt>() {
        if let Ok(i) = obj.extract::<i64>() {
            return Ok(Value::from(i));
        }
        return Ok(Value::from(obj.extract::<u64>()?));
    }
    if let Ok(f) = obj.cast::<PyFloat>() {
        return Ok(serde_json::Number::from_f64(f.value()).map_or(Value::Null, Value::Number));
    }
    if let Ok(s) = obj.cast::<PyString>() {
        return Ok(Value::String(s.to_str()?.to_owned()));
    }
    if let Ok(d) = obj.cast::<PyDict>() {
        let mut map = Map::new();
        for (k, v) in d.iter() {
            let key: String = k.extract().map_err(|_| PyTypeError::new_err("dictionary keys must be str"))?;
            map.insert(key, py_to_json(&v)?);
        }
        return Ok(Value::Object(map));
    }
    if obj.is_instance_of::<PyList>() || obj.is_instance_of::<PyTuple>() {
        let items: PyResult<Vec<Value>> = obj.try_iter()?.map(|item| py_to_json(&item?)).collect();
        return Ok(Value::Array(items?));
    }
    // numpy scalars and other numbers
    if let Ok(f) = obj.extract::<f64>() {
        return Ok(serde_json::Number::from_f64(f).map_or(Value::Null, Value::Number));
    }
    Err(PyTypeError::new_err(format!(
        "cannot use a {} as a setting: pass None, bool, int, float, str, list or dict",
        obj.get_type().name()?
    )))
}

/// `base` with the keyword arguments `overrides` applied (nested dicts merge into nested tables),
/// checked as serde reads a config file: an unknown key is a [`Error::Config`] naming `section`.
pub fn with_overrides<T: Clone + Serialize + DeserializeOwned>(
    base: &T,
    section: &str,
    overrides: Option<&Bound<'_, PyDict>>,
) -> PyResult<T> {
    let Some(overrides) = overrides.filter(|d| !d.is_empty()) else {
        return Ok(base.clone());
    };
    // One key at a time, so that an error names the key (`tempo.rate_span`) as a config file's
    // would; an unknown key is an error at the section (`unknown field ...`, with the valid ones).
    let mut value = to_json(base, section).py()?;
    for (key, over) in overrides.iter() {
        let key: String = key.extract().map_err(|_| PyTypeError::new_err("keyword names must be str"))?;
        let known = value.get(&key).is_some();
        merge(&mut value, Value::Object(Map::from_iter([(key.clone(), py_to_json(&over)?)])));
        let field = if known { format!("{section}.{key}") } else { section.to_owned() };
        from_json::<T>(&field, value.clone()).py()?;
    }
    from_json(section, value).py()
}

fn from_json<T: DeserializeOwned>(section: &str, value: Value) -> Result<T> {
    serde_json::from_value(value).map_err(|e| Error::config(section, e.to_string()))
}

fn merge(base: &mut Value, over: Value) {
    match (base, over) {
        (Value::Object(b), Value::Object(o)) => {
            for (k, v) in o {
                match b.get_mut(&k) {
                    Some(slot) if slot.is_object() && v.is_object() => merge(slot, v),
                    _ => {
                        b.insert(k, v);
                    }
                }
            }
        }
        (b, o) => *b = o,
    }
}

/// A float32 array's values in C order and its shape. A C-contiguous float32 buffer is copied
/// straight into the vector; anything else (float64, lists, strided views) is converted by numpy
/// first (`numpy.ascontiguousarray(obj, dtype=numpy.float32)`).
pub fn f32_array(obj: &Bound<'_, PyAny>) -> PyResult<(Vec<f32>, Vec<usize>)> {
    let py = obj.py();
    let buffer = match PyBuffer::<f32>::get(obj) {
        Ok(b) if b.is_c_contiguous() => b,
        _ => {
            let converted = numpy(py)?.getattr("ascontiguousarray")?.call((obj,), Some(&float32_kw(py)?))?;
            PyBuffer::<f32>::get(&converted)?
        }
    };
    Ok((buffer.to_vec(py)?, buffer.shape().to_vec()))
}

fn float32_kw(py: Python<'_>) -> PyResult<Bound<'_, PyDict>> {
    let kw = PyDict::new(py);
    kw.set_item("dtype", numpy(py)?.getattr("float32")?)?;
    Ok(kw)
}

/// The numpy module (imported once).
pub fn numpy(py: Python<'_>) -> PyResult<&Bound<'_, PyModule>> {
    static NUMPY: PyOnceLock<Py<PyModule>> = PyOnceLock::new();
    NUMPY.get_or_try_init(py, || Ok::<_, PyErr>(py.import("numpy")?.unbind())).map(|m| m.bind(py))
}

/// A new writable numpy array of `values` with `shape` (float32, C order).
pub fn f32_ndarray<'py>(py: Python<'py>, values: &[f32], shape: &[usize]) -> PyResult<Bound<'py, PyAny>> {
    let bytes: Vec<u8> = values.iter().flat_map(|v| v.to_ne_bytes()).collect();
    let np = numpy(py)?;
    let flat = np.getattr("frombuffer")?.call1((PyByteArray::new(py, &bytes), np.getattr("float32")?))?;
    flat.call_method1("reshape", (PyTuple::new(py, shape)?,))
}

/// A new writable numpy array of `bytes` with `shape` (uint8, C order): a camera frame.
pub fn u8_ndarray<'py>(py: Python<'py>, bytes: &[u8], shape: &[usize]) -> PyResult<Bound<'py, PyAny>> {
    let np = numpy(py)?;
    let flat = np.getattr("frombuffer")?.call1((PyByteArray::new(py, bytes), np.getattr("uint8")?))?;
    flat.call_method1("reshape", (PyTuple::new(py, shape)?,))
}

/// An image's bytes and shape `[H, W, C]` (uint8; anything else is converted by numpy).
pub fn u8_image(obj: &Bound<'_, PyAny>) -> PyResult<(Vec<u8>, Vec<usize>)> {
    let py = obj.py();
    let buffer = match PyBuffer::<u8>::get(obj) {
        Ok(b) if b.is_c_contiguous() => b,
        _ => {
            let kw = PyDict::new(py);
            kw.set_item("dtype", numpy(py)?.getattr("uint8")?)?;
            let converted = numpy(py)?.getattr("ascontiguousarray")?.call((obj,), Some(&kw))?;
            PyBuffer::<u8>::get(&converted)?
        }
    };
    Ok((buffer.to_vec(py)?, buffer.shape().to_vec()))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn overrides_merge_into_nested_tables() {
        let mut base = serde_json::json!({"n_p": 10, "delta": {"eta": 0.05, "min": 0.4}});
        merge(&mut base, serde_json::json!({"n_p": 4, "delta": {"eta": 0.1}}));
        assert_eq!(base, serde_json::json!({"n_p": 4, "delta": {"eta": 0.1, "min": 0.4}}));
    }

    #[test]
    fn json_values_keep_the_numbers_their_text_has() {
        let cfg = tempo_core::Config::default();
        let v = to_json(&cfg.tempo, "tempo").unwrap();
        assert_eq!(v["delta"]["beta"], serde_json::json!(0.9));
        assert_eq!(to_json(&f32::NAN, "x").unwrap(), Value::Null);
        let back: tempo_core::TempoConfig = from_json("tempo", v).unwrap();
        assert_eq!(back, cfg.tempo);
        let err = from_json::<tempo_core::TempoConfig>("tempo", serde_json::json!({"np": 4})).unwrap_err();
        assert!(err.to_string().contains("`tempo`") && err.to_string().contains("np"), "{err}");
    }
}
