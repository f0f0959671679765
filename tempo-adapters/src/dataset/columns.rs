//! Arrow schemas of the three parquet tables and conversions between columns and plain vectors.
//!
//! Column types follow what LeRobot 0.4.4 writes through Hugging Face `datasets`: vectors as
//! `fixed_size_list<item: float>[n]` (`Sequence(length=n, Value("float32"))`), scalars as `float`
//! or `int64`, images as `struct<bytes: binary, path: string>` (`datasets.Image()`, PNG bytes).
//! The reader also accepts the variants older writers and pandas produce (variable-size and
//! large lists, `double`, `int32`, large and view strings and binaries).

use std::path::Path;
use std::sync::Arc;

use arrow_array::cast::AsArray;
use arrow_array::types::{Float32Type, Float64Type, Int32Type, Int64Type, UInt32Type, UInt64Type};
use arrow_array::{
    Array, ArrayRef, BinaryArray, FixedSizeListArray, Float32Array, Float64Array, Int64Array, ListArray,
    RecordBatch, StringArray, StructArray,
};
use arrow_buffer::OffsetBuffer;
use arrow_schema::{DataType, Field, Fields, Metadata, Schema, SchemaRef};
use serde_json::json;
use tempo_core::{Image, Result};

use super::io::{file_error, format_error};
use super::layout::{
    ACTION_KEY, EPISODE_INDEX_KEY, FRAME_INDEX_KEY, IMAGE_KEY, INDEX_KEY, STATE_KEY, TASK_INDEX_KEY,
    TIMESTAMP_KEY,
};
use super::png_codec;

/// The list item field pyarrow and `datasets` use.
fn item_field(dtype: DataType) -> Arc<Field> {
    Arc::new(Field::new("item", dtype, true))
}

/// `struct<bytes: binary, path: string>`, the arrow type of `datasets.Image()`.
pub fn image_fields() -> Fields {
    Fields::from(vec![Field::new("bytes", DataType::Binary, true), Field::new("path", DataType::Utf8, true)])
}

/// Schema of the frame table, with the `huggingface` metadata of [`data_hf_metadata`].
pub fn data_schema(state_dim: usize, action_dim: usize, images: bool) -> SchemaRef {
    let vector = |n: usize| DataType::FixedSizeList(item_field(DataType::Float32), n as i32);
    let mut fields = vec![
        Field::new(STATE_KEY, vector(state_dim), true),
        Field::new(ACTION_KEY, vector(action_dim), true),
    ];
    if images {
        fields.push(Field::new(IMAGE_KEY, DataType::Struct(image_fields()), true));
    }
    fields.push(Field::new(TIMESTAMP_KEY, DataType::Float32, true));
    for key in [FRAME_INDEX_KEY, EPISODE_INDEX_KEY, INDEX_KEY, TASK_INDEX_KEY] {
        fields.push(Field::new(key, DataType::Int64, true));
    }
    let metadata = [data_hf_metadata(state_dim, action_dim, images)];
    Arc::new(Schema::new(fields).with_metadata(metadata.into_iter().collect::<Metadata>()))
}

/// The `huggingface` key-value metadata `datasets` writes beside the frame table, so that
/// `datasets.Dataset.from_parquet` without explicit features still decodes the image column.
/// `Sequence` is the spelling every `datasets` version reads (4.x maps it to `List`).
pub fn data_hf_metadata(state_dim: usize, action_dim: usize, images: bool) -> (String, String) {
    let value = |dtype: &str| json!({"dtype": dtype, "_type": "Value"});
    let seq = |n: usize| json!({"feature": value("float32"), "length": n, "_type": "Sequence"});
    let mut features = serde_json::Map::new();
    features.insert(STATE_KEY.into(), seq(state_dim));
    features.insert(ACTION_KEY.into(), seq(action_dim));
    if images {
        features.insert(IMAGE_KEY.into(), json!({"_type": "Image"}));
    }
    features.insert(TIMESTAMP_KEY.into(), value("float32"));
    for key in [FRAME_INDEX_KEY, EPISODE_INDEX_KEY, INDEX_KEY, TASK_INDEX_KEY] {
        features.insert(key.into(), value("int64"));
    }
    ("huggingface".to_owned(), json!({"info": {"features": features}}).to_string())
}

/// Row-major `rows x dim` values as a `fixed_size_list<float>[dim]` column.
pub fn f32_vectors(values: &[f32], dim: usize) -> ArrayRef {
    let list = FixedSizeListArray::new(
        item_field(DataType::Float32),
        dim as i32,
        Arc::new(Float32Array::from(values.to_vec())),
        None,
    );
    Arc::new(list)
}

/// An `int64` column.
pub fn i64_column(values: Vec<i64>) -> ArrayRef {
    Arc::new(Int64Array::from(values))
}

/// The image column from PNG bytes and file names.
pub fn image_column(pngs: &[Vec<u8>], names: Vec<String>) -> ArrayRef {
    let bytes = BinaryArray::from_iter_values(pngs.iter().map(Vec::as_slice));
    let paths = StringArray::from(names);
    Arc::new(StructArray::new(image_fields(), vec![Arc::new(bytes), Arc::new(paths)], None))
}

/// One `list<double>` per row, each of the same `dim`.
pub fn f64_lists(values: Vec<f64>, dim: usize) -> ArrayRef {
    let rows = values.len().checked_div(dim).unwrap_or(0);
    let offsets = OffsetBuffer::from_lengths(std::iter::repeat_n(dim, rows));
    Arc::new(ListArray::new(
        item_field(DataType::Float64),
        offsets,
        Arc::new(Float64Array::from(values)),
        None,
    ))
}

/// One `list<list<list<double>>>` of shape `[dim, 1, 1]` per row (LeRobot's image statistics).
pub fn f64_lists_chw(values: Vec<f64>, dim: usize) -> ArrayRef {
    let n = values.len();
    let single = |inner: ArrayRef, dtype: DataType| -> ArrayRef {
        let len = inner.len();
        Arc::new(ListArray::new(
            item_field(dtype),
            OffsetBuffer::from_lengths(std::iter::repeat_n(1, len)),
            inner,
            None,
        ))
    };
    let w: ArrayRef = Arc::new(Float64Array::from(values));
    let h = single(w, DataType::Float64);
    let c = single(h.clone(), h.data_type().clone());
    let rows = n.checked_div(dim).unwrap_or(0);
    let offsets = OffsetBuffer::from_lengths(std::iter::repeat_n(dim, rows));
    Arc::new(ListArray::new(item_field(c.data_type().clone()), offsets, c, None))
}

/// One `list<int64>` of a single value per row.
pub fn i64_singletons(values: Vec<i64>) -> ArrayRef {
    let offsets = OffsetBuffer::from_lengths(std::iter::repeat_n(1, values.len()));
    Arc::new(ListArray::new(item_field(DataType::Int64), offsets, Arc::new(Int64Array::from(values)), None))
}

/// One `list<string>` per row.
pub fn string_lists(rows: &[Vec<String>]) -> ArrayRef {
    let offsets = OffsetBuffer::from_lengths(rows.iter().map(Vec::len));
    let values = StringArray::from_iter_values(rows.iter().flatten());
    Arc::new(ListArray::new(item_field(DataType::Utf8), offsets, Arc::new(values), None))
}

/// A record batch from named columns; the schema follows the columns' types and carries `metadata`.
pub fn batch(
    columns: Vec<(String, ArrayRef)>,
    metadata: Vec<(String, String)>,
    path: &Path,
) -> Result<RecordBatch> {
    let fields: Vec<Field> =
        columns.iter().map(|(n, a)| Field::new(n, a.data_type().clone(), true)).collect();
    let schema = Schema::new(fields).with_metadata(metadata.into_iter().collect::<Metadata>());
    RecordBatch::try_new(Arc::new(schema), columns.into_iter().map(|(_, a)| a).collect())
        .map_err(|e| file_error("arrow", path, e))
}

/// Reads columns of one record batch of the file at `path`, with errors that name the file.
pub struct Columns<'a> {
    /// The batch.
    pub batch: &'a RecordBatch,
    /// The file it came from.
    pub path: &'a Path,
    /// Index of the batch's first row within the file, for messages.
    pub first_row: usize,
}

impl Columns<'_> {
    fn column(&self, name: &str) -> Result<&ArrayRef> {
        self.batch
            .column_by_name(name)
            .ok_or_else(|| format_error(self.path, format!("has no column `{name}`")))
    }

    /// Whether the file has a column `name`.
    pub fn has(&self, name: &str) -> bool {
        self.batch.column_by_name(name).is_some()
    }

    fn no_nulls(&self, name: &str, a: &dyn Array) -> Result<()> {
        match a.nulls().and_then(|n| (0..a.len()).find(|&i| n.is_null(i))) {
            None => Ok(()),
            Some(i) => {
                Err(format_error(self.path, format!("column `{name}` is null at row {}", self.first_row + i)))
            }
        }
    }

    /// A numeric column (or the flattened values of a list column) as `f64`.
    fn numbers(&self, name: &str, a: &dyn Array) -> Result<Vec<f64>> {
        self.no_nulls(name, a)?;
        let v: Vec<f64> = if let Some(x) = a.as_primitive_opt::<Float32Type>() {
            x.values().iter().map(|v| f64::from(*v)).collect()
        } else if let Some(x) = a.as_primitive_opt::<Float64Type>() {
            x.values().to_vec()
        } else if let Some(x) = a.as_primitive_opt::<Int64Type>() {
            x.values().iter().map(|v| *v as f64).collect()
        } else if let Some(x) = a.as_primitive_opt::<Int32Type>() {
            x.values().iter().map(|v| f64::from(*v)).collect()
        } else if let Some(x) = a.as_primitive_opt::<UInt64Type>() {
            x.values().iter().map(|v| *v as f64).collect()
        } else if let Some(x) = a.as_primitive_opt::<UInt32Type>() {
            x.values().iter().map(|v| f64::from(*v)).collect()
        } else {
            return Err(format_error(
                self.path,
                format!("column `{name}` has type {}, expected numbers", a.data_type()),
            ));
        };
        Ok(v)
    }

    /// An integer column.
    pub fn ints(&self, name: &str) -> Result<Vec<i64>> {
        let a = self.column(name)?;
        self.no_nulls(name, a)?;
        if let Some(x) = a.as_primitive_opt::<Int64Type>() {
            return Ok(x.values().to_vec());
        }
        if let Some(x) = a.as_primitive_opt::<Int32Type>() {
            return Ok(x.values().iter().map(|v| i64::from(*v)).collect());
        }
        if let Some(x) = a.as_primitive_opt::<UInt32Type>() {
            return Ok(x.values().iter().map(|v| i64::from(*v)).collect());
        }
        Err(format_error(self.path, format!("column `{name}` has type {}, expected int64", a.data_type())))
    }

    /// A float column, as `f32`.
    pub fn floats(&self, name: &str) -> Result<Vec<f32>> {
        let a = self.column(name)?;
        Ok(self.numbers(name, a.as_ref())?.into_iter().map(|v| v as f32).collect())
    }

    /// The row lengths and flattened values of a list column of any kind.
    fn list(&self, name: &str) -> Result<(Vec<usize>, ArrayRef)> {
        let a = self.column(name)?;
        self.no_nulls(name, a)?;
        let sliced = |values: &ArrayRef, offsets: Vec<usize>| {
            let (start, end) = (offsets[0], *offsets.last().unwrap_or(&0));
            let lengths = offsets.windows(2).map(|w| w[1] - w[0]).collect();
            (lengths, values.slice(start, end - start))
        };
        if let Some(l) = a.as_fixed_size_list_opt() {
            let n = l.value_length() as usize;
            let start = l.offset() * n;
            return Ok((vec![n; l.len()], l.values().slice(start, l.len() * n)));
        }
        if let Some(l) = a.as_list_opt::<i32>() {
            return Ok(sliced(l.values(), l.value_offsets().iter().map(|o| *o as usize).collect()));
        }
        if let Some(l) = a.as_list_opt::<i64>() {
            return Ok(sliced(l.values(), l.value_offsets().iter().map(|o| *o as usize).collect()));
        }
        Err(format_error(self.path, format!("column `{name}` has type {}, expected a list", a.data_type())))
    }

    /// A vector column of `dim` floats per row, flattened row-major.
    pub fn vectors(&self, name: &str, dim: usize) -> Result<Vec<f32>> {
        let (lengths, values) = self.list(name)?;
        if let Some(i) = lengths.iter().position(|&l| l != dim) {
            return Err(format_error(
                self.path,
                format!(
                    "column `{name}` has {} values at row {}; info.json says {dim}",
                    lengths[i],
                    self.first_row + i
                ),
            ));
        }
        Ok(self.numbers(name, values.as_ref())?.into_iter().map(|v| v as f32).collect())
    }

    /// A string column.
    pub fn strings(&self, name: &str) -> Result<Vec<String>> {
        let a = self.column(name)?;
        self.no_nulls(name, a)?;
        strings_of(a.as_ref()).ok_or_else(|| {
            format_error(self.path, format!("column `{name}` has type {}, expected strings", a.data_type()))
        })
    }

    /// The image column, decoded. A frame whose `bytes` are null is read from `path`, relative to
    /// `root`, as `datasets` does.
    pub fn images(&self, name: &str, root: &Path) -> Result<Vec<Image>> {
        let a = self.column(name)?;
        let s = a.as_struct_opt().ok_or_else(|| {
            format_error(
                self.path,
                format!("column `{name}` has type {}, expected struct<bytes, path>", a.data_type()),
            )
        })?;
        let bytes = s.column_by_name("bytes");
        let paths = s.column_by_name("path").and_then(|p| strings_opt(p.as_ref()));
        let mut out = Vec::with_capacity(s.len());
        for i in 0..s.len() {
            let row = self.first_row + i;
            let inline = bytes.filter(|b| b.is_valid(i)).and_then(|b| binary_at(b.as_ref(), i));
            let image = match (inline, paths.as_ref().and_then(|p| p[i].as_deref())) {
                (Some(png), _) => png_codec::decode(png, self.path, row)?,
                (None, Some(file)) => {
                    let file = root.join(file);
                    let png =
                        std::fs::read(&file).map_err(|e| tempo_core::Error::io("cannot read", &file, e))?;
                    png_codec::decode(&png, &file, row)?
                }
                (None, None) => {
                    return Err(format_error(
                        self.path,
                        format!("image of row {row} has neither bytes nor a path"),
                    ));
                }
            };
            out.push(image);
        }
        Ok(out)
    }
}

fn binary_at(a: &dyn Array, i: usize) -> Option<&[u8]> {
    if let Some(b) = a.as_binary_opt::<i32>() {
        return Some(b.value(i));
    }
    if let Some(b) = a.as_binary_opt::<i64>() {
        return Some(b.value(i));
    }
    a.as_binary_view_opt().map(|b| b.value(i))
}

fn strings_opt(a: &dyn Array) -> Option<Vec<Option<String>>> {
    let get = |valid: bool, s: &str| valid.then(|| s.to_owned());
    if let Some(s) = a.as_string_opt::<i32>() {
        return Some((0..s.len()).map(|i| get(s.is_valid(i), s.value(i))).collect());
    }
    if let Some(s) = a.as_string_opt::<i64>() {
        return Some((0..s.len()).map(|i| get(s.is_valid(i), s.value(i))).collect());
    }
    a.as_string_view_opt().map(|s| (0..s.len()).map(|i| get(s.is_valid(i), s.value(i))).collect())
}

fn strings_of(a: &dyn Array) -> Option<Vec<String>> {
    strings_opt(a).map(|v| v.into_iter().map(Option::unwrap_or_default).collect())
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn chw_lists_have_shape_c_1_1() {
        let a = f64_lists_chw(vec![1.0, 2.0, 3.0, 4.0, 5.0, 6.0], 3);
        assert_eq!(a.len(), 2);
        let outer = a.as_list::<i32>();
        let mid = outer.value(1);
        assert_eq!(mid.len(), 3);
        let inner = mid.as_list::<i32>().value(2);
        let leaf = inner.as_list::<i32>().value(0);
        assert_eq!(leaf.as_primitive::<Float64Type>().values().to_vec(), vec![6.0]);
    }

    #[test]
    fn lists_of_any_kind_read_back() {
        let b = batch(
            vec![
                ("v".to_owned(), f32_vectors(&[1.0, 2.0, 3.0, 4.0], 2)),
                ("l".to_owned(), f64_lists(vec![1.0, 2.0, 3.0, 4.0], 2)),
            ],
            Vec::new(),
            Path::new("x"),
        )
        .unwrap();
        let c = Columns { batch: &b, path: Path::new("x.parquet"), first_row: 0 };
        assert_eq!(c.vectors("v", 2).unwrap(), [1.0, 2.0, 3.0, 4.0]);
        assert_eq!(c.vectors("l", 2).unwrap(), [1.0, 2.0, 3.0, 4.0]);
        let err = c.vectors("v", 3).unwrap_err().to_string();
        assert!(err.contains("x.parquet") && err.contains("row 0"), "{err}");
        assert!(c.ints("missing").unwrap_err().to_string().contains("has no column `missing`"));
    }
}
