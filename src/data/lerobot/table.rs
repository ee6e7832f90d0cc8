//! LeRobot's parquet tables through arrow-rs: whole columns out of a file (vectors, integers, floats,
//! strings, image bytes), and record batches into one. Every mismatch names the file and the column.

use arrow_array::{
    Array, ArrayRef, BinaryArray, FixedSizeListArray, Float32Array, Float64Array, Int32Array, Int64Array, LargeBinaryArray, LargeListArray,
    LargeStringArray, ListArray, RecordBatch, StringArray, StringViewArray, StructArray,
};
use parquet::arrow::arrow_reader::ParquetRecordBatchReaderBuilder;
use parquet::arrow::{ArrowWriter, ProjectionMask};
use std::collections::HashMap;
use std::path::Path;
use std::sync::Arc;

/// Columns of one parquet file, read whole (a LeRobot data file is at most ~100 MB by default).
pub struct Table {
    pub path: String,
    pub rows: usize,
    columns: HashMap<String, ArrayRef>,
}

impl Table {
    /// Reads the named columns of `path` (all of them when `columns` is None); a missing one is an error.
    pub fn read(path: &Path, columns: Option<&[&str]>) -> Result<Self, String> {
        let name = path.display().to_string();
        let file = std::fs::File::open(path).map_err(|e| format!("{name}: {e}"))?;
        let builder = ParquetRecordBatchReaderBuilder::try_new(file).map_err(|e| format!("{name}: not a parquet file: {e}"))?;
        let schema = builder.schema().clone();
        let wanted: Vec<usize> = match columns {
            None => (0..schema.fields().len()).collect(),
            Some(cols) => cols
                .iter()
                .map(|c| {
                    schema.index_of(c).map_err(|_| {
                        let have: Vec<&String> = schema.fields().iter().map(|f| f.name()).collect();
                        format!("{name}: has no column '{c}' (it has {have:?})")
                    })
                })
                .collect::<Result<_, _>>()?,
        };
        let mask = ProjectionMask::roots(builder.parquet_schema(), wanted.iter().copied());
        let reader = builder.with_projection(mask).with_batch_size(8192).build().map_err(|e| format!("{name}: {e}"))?;
        let batches: Vec<RecordBatch> = reader.collect::<Result<_, _>>().map_err(|e| format!("{name}: {e}"))?;
        let mut columns = HashMap::new();
        let rows = batches.iter().map(RecordBatch::num_rows).sum();
        if let Some(first) = batches.first() {
            for (i, field) in first.schema().fields().iter().enumerate() {
                let parts: Vec<&dyn Array> = batches.iter().map(|b| b.column(i).as_ref()).collect();
                let whole = arrow_select::concat::concat(&parts).map_err(|e| format!("{name} column {}: {e}", field.name()))?;
                columns.insert(field.name().clone(), whole);
            }
        }
        Ok(Self { path: name, rows, columns })
    }

    pub fn has(&self, column: &str) -> bool {
        self.columns.contains_key(column)
    }

    fn column(&self, column: &str) -> Result<&ArrayRef, String> {
        self.columns.get(column).ok_or_else(|| format!("{}: has no column '{column}'", self.path))
    }

    fn bad(&self, column: &str, what: &str) -> String {
        let t = self.columns.get(column).map(|c| c.data_type().to_string()).unwrap_or_default();
        format!("{}: column '{column}' is {t}, not {what}", self.path)
    }

    /// An integer column (int64 or int32).
    pub fn ints(&self, column: &str) -> Result<Vec<i64>, String> {
        let c = self.column(column)?;
        if let Some(a) = c.as_any().downcast_ref::<Int64Array>() {
            return Ok(a.iter().map(|v| v.unwrap_or(-1)).collect());
        }
        if let Some(a) = c.as_any().downcast_ref::<Int32Array>() {
            return Ok(a.iter().map(|v| v.map_or(-1, i64::from)).collect());
        }
        Err(self.bad(column, "integers"))
    }

    /// A float column (float32 or float64).
    pub fn floats(&self, column: &str) -> Result<Vec<f64>, String> {
        let c = self.column(column)?;
        floats_of(c.as_ref()).ok_or_else(|| self.bad(column, "floats"))
    }

    /// A column of float vectors (fixed-size or variable lists of float32 or float64), row by row.
    pub fn vectors(&self, column: &str) -> Result<Vec<Vec<f64>>, String> {
        let c = self.column(column)?;
        let rows: Option<Vec<Vec<f64>>> = if let Some(a) = c.as_any().downcast_ref::<FixedSizeListArray>() {
            (0..a.len()).map(|i| floats_of(a.value(i).as_ref())).collect()
        } else if let Some(a) = c.as_any().downcast_ref::<ListArray>() {
            (0..a.len()).map(|i| floats_of(a.value(i).as_ref())).collect()
        } else if let Some(a) = c.as_any().downcast_ref::<LargeListArray>() {
            (0..a.len()).map(|i| floats_of(a.value(i).as_ref())).collect()
        } else {
            floats_of(c.as_ref()).map(|v| v.into_iter().map(|x| vec![x]).collect())
        };
        rows.ok_or_else(|| self.bad(column, "float vectors"))
    }

    /// A string column (utf8, large utf8 or view).
    pub fn strings(&self, column: &str) -> Result<Vec<String>, String> {
        let c = self.column(column)?;
        let s = |v: Option<&str>| v.unwrap_or_default().to_string();
        if let Some(a) = c.as_any().downcast_ref::<StringArray>() {
            return Ok(a.iter().map(s).collect());
        }
        if let Some(a) = c.as_any().downcast_ref::<LargeStringArray>() {
            return Ok(a.iter().map(s).collect());
        }
        if let Some(a) = c.as_any().downcast_ref::<StringViewArray>() {
            return Ok(a.iter().map(s).collect());
        }
        Err(self.bad(column, "strings"))
    }

    /// An image column as Hugging Face datasets stores it (`struct<bytes, path>`): each row's encoded bytes.
    pub fn image_bytes(&self, column: &str) -> Result<Vec<Vec<u8>>, String> {
        let c = self.column(column)?;
        let s = c.as_any().downcast_ref::<StructArray>().ok_or_else(|| self.bad(column, "struct<bytes, path> images"))?;
        let bytes = s.column_by_name("bytes").ok_or_else(|| self.bad(column, "struct<bytes, path> images"))?;
        if let Some(b) = bytes.as_any().downcast_ref::<BinaryArray>() {
            return Ok(b.iter().map(|v| v.unwrap_or_default().to_vec()).collect());
        }
        if let Some(b) = bytes.as_any().downcast_ref::<LargeBinaryArray>() {
            return Ok(b.iter().map(|v| v.unwrap_or_default().to_vec()).collect());
        }
        Err(self.bad(column, "struct<bytes: binary, path> images"))
    }
}

fn floats_of(a: &dyn Array) -> Option<Vec<f64>> {
    if let Some(f) = a.as_any().downcast_ref::<Float32Array>() {
        return Some(f.values().iter().map(|&x| f64::from(x)).collect());
    }
    a.as_any().downcast_ref::<Float64Array>().map(|f| f.values().to_vec())
}

/// Writes one record batch to `path` (snappy, as pyarrow does), with `metadata` key-values in the schema.
pub fn write(path: &Path, batch: RecordBatch, metadata: &[(&str, String)]) -> Result<(), String> {
    let name = path.display().to_string();
    if let Some(dir) = path.parent() {
        std::fs::create_dir_all(dir).map_err(|e| format!("{}: {e}", dir.display()))?;
    }
    let md: HashMap<String, String> = metadata.iter().map(|(k, v)| (k.to_string(), v.clone())).collect();
    let schema = Arc::new(batch.schema().as_ref().clone().with_metadata(md));
    let batch = batch.with_schema(schema.clone()).map_err(|e| format!("{name}: {e}"))?;
    let props = parquet::file::properties::WriterProperties::builder().set_compression(parquet::basic::Compression::SNAPPY).build();
    let file = std::fs::File::create(path).map_err(|e| format!("{name}: {e}"))?;
    let mut w = ArrowWriter::try_new(file, schema, Some(props)).map_err(|e| format!("{name}: {e}"))?;
    w.write(&batch).map_err(|e| format!("{name}: {e}"))?;
    w.close().map_err(|e| format!("{name}: {e}"))?;
    Ok(())
}
