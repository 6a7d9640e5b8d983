//! The tables' columns: one list per table, from which both the Delta schema (table creation)
//! and the Arrow record batches (writes) are derived, so the two never disagree.

use std::sync::{Arc, OnceLock};

use deltalake_core::arrow::array::{
    ArrayRef, BinaryBuilder, BooleanBuilder, Float64Builder, Int32Builder, Int64Builder,
    ListBuilder, StringBuilder, new_null_array,
};
use deltalake_core::arrow::datatypes::{DataType as ArrowType, Field, SchemaRef};
use deltalake_core::arrow::record_batch::RecordBatch;
use deltalake_core::kernel::{ArrayType, DataType, StructField};

use crate::quality::Kind;
use crate::{Error, Result};

/// A column's type.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum ColumnType {
    /// UTF-8 string.
    Str,
    /// 64-bit integer.
    I64,
    /// 32-bit integer.
    I32,
    /// 64-bit float.
    F64,
    /// Boolean.
    Bool,
    /// Bytes.
    Bin,
    /// List of strings.
    StrList,
    /// List of 64-bit floats.
    F64List,
}

/// One value of a row.
#[derive(Debug, Clone, PartialEq)]
pub enum Value {
    /// A string.
    Str(String),
    /// An integer.
    I64(i64),
    /// A 32-bit integer.
    I32(i32),
    /// A float.
    F64(f64),
    /// A boolean.
    Bool(bool),
    /// Bytes.
    Bin(Vec<u8>),
    /// Strings.
    StrList(Vec<String>),
    /// Floats.
    F64List(Vec<f64>),
    /// Null.
    Null,
}

/// A table: its name, columns and partition columns.
#[derive(Debug, Clone, PartialEq)]
pub struct TableSpec {
    /// Folder name under the catalog root.
    pub name: &'static str,
    /// `(name, type, nullable)`.
    pub columns: Vec<(&'static str, ColumnType, bool)>,
    /// Partition columns (Hive-style folders).
    pub partition_by: Vec<&'static str>,
}

fn pose_columns(prefix: &'static str) -> Vec<(&'static str, ColumnType, bool)> {
    // Leaked once per process (the spec is built once): the column names are static by design.
    ["x", "y", "z", "qw", "qx", "qy", "qz"]
        .into_iter()
        .map(|c| {
            (
                &*Box::leak(format!("{prefix}_{c}").into_boxed_str()),
                ColumnType::F64,
                false,
            )
        })
        .collect()
}

/// The `sessions` table: one row per session (DESIGN.md §7), its quality metrics the
/// columns of [`crate::METRICS`].
pub fn sessions_spec() -> TableSpec {
    static SPEC: OnceLock<TableSpec> = OnceLock::new();
    SPEC.get_or_init(build_sessions_spec).clone()
}

fn build_sessions_spec() -> TableSpec {
    use ColumnType::*;
    let mut columns = vec![
        ("session_id", Str, false),
        ("source", Str, false),
        ("task", Str, false),
        ("operator", Str, false),
    ];
    columns.extend([
        ("n_frames", I64, false),
        ("accepted", Bool, false),
        ("reject_reasons", StrList, false),
    ]);
    columns.extend(quality_columns());
    columns.extend([
        ("gripper_open_m", F64, true),
        ("gripper_closed_m", F64, true),
        ("ingest_version", Str, false),
        ("ingest_id", Str, false),
        ("ingested_at_ms", I64, false),
        ("task_start_ns", I64, true),
        ("task_end_ns", I64, true),
        ("scene", Str, true),
        ("grid_period_ns", I64, true),
        ("quality_limits", Str, true),
        ("chest_fx_px", F64, true),
        ("hand_fx_px", F64, true),
    ]);
    TableSpec {
        name: "sessions",
        columns,
        partition_by: vec![],
    }
}

/// The `sessions` columns of the quality table: a count as a nullable integer, a measurement
/// as a nullable float (null where it could not be computed).
fn quality_columns() -> Vec<(&'static str, ColumnType, bool)> {
    crate::quality::quality_columns()
        .into_iter()
        .map(|(name, m, _)| {
            let ty = match m.spec().kind {
                Kind::Real => ColumnType::F64,
                Kind::Count => ColumnType::I64,
            };
            // Leaked once per process (the spec is built once): the names are static by design.
            (&*Box::leak(name.into_boxed_str()), ty, true)
        })
        .collect()
}

/// The `frames` table: one row per 10 Hz step, partitioned by session.
pub fn frames_spec() -> TableSpec {
    static SPEC: OnceLock<TableSpec> = OnceLock::new();
    SPEC.get_or_init(build_frames_spec).clone()
}

fn build_frames_spec() -> TableSpec {
    use ColumnType::*;
    let mut columns = vec![
        ("session_id", Str, false),
        ("ingest_id", Str, false),
        ("frame_index", I32, false),
        ("t_ns", I64, false),
    ];
    columns.extend(pose_columns("chest"));
    columns.extend(pose_columns("hand"));
    columns.extend(pose_columns("rel"));
    columns.extend([
        ("base_x", F64, false),
        ("base_y", F64, false),
        ("base_yaw", F64, false),
        ("gripper", F64, true),
        ("chest_jpeg", Bin, false),
        ("hand_jpeg", Bin, false),
        ("chest_image_dt_ms", F64, false),
        ("hand_image_dt_ms", F64, false),
        // The session's verdict on each of its frames (null in catalogs written before).
        ("accepted", Bool, true),
    ]);
    TableSpec {
        name: "frames",
        columns,
        partition_by: vec!["session_id"],
    }
}

/// The `labels` table: one row per frame and label set, partitioned by label set. A row is
/// visible only with its set's row in `label_sets` (same `label_set` and `build_id`): a build
/// commits its rows first and its `label_sets` row last, so a build killed between the two
/// leaves nothing visible. Rows written before `label_sets` existed have a null `build_id`
/// and carry the set's columns themselves (variant, snapshot, `stats` on every row): they
/// read as they always did.
pub fn labels_spec() -> TableSpec {
    use ColumnType::*;
    TableSpec {
        name: "labels",
        columns: vec![
            ("label_set", Str, false),
            ("variant", Str, false),
            ("snapshot", Str, false),
            ("snapshot_sessions_version", I64, false),
            ("snapshot_frames_version", I64, false),
            ("session_id", Str, false),
            ("frame_index", I32, false),
            ("t_ns", I64, false),
            ("state", F64List, false),
            ("delta_state", F64List, false),
            ("action", F64List, false),
            ("valid", Bool, false),
            // Null from `label_sets` on: the set's statistics are its row there.
            ("stats", Str, true),
            ("labeling_version", Str, false),
            ("build_id", Str, true),
        ],
        partition_by: vec!["label_set"],
    }
}

/// The `label_sets` table: one row per label set, the commit point of its build. What every
/// row of the set shares: how and from what it was built, its normalisation statistics (JSON
/// `mumi_labeling::Stats`), the name of each position of the `state`, `delta_state` and
/// `action` lists (`state_names`; `action_names`, which `delta_state` shares) and its counts.
pub fn label_sets_spec() -> TableSpec {
    use ColumnType::*;
    TableSpec {
        name: "label_sets",
        columns: vec![
            ("label_set", Str, false),
            ("build_id", Str, false),
            ("variant", Str, false),
            ("snapshot", Str, false),
            ("snapshot_sessions_version", I64, false),
            ("snapshot_frames_version", I64, false),
            ("labeling_version", Str, false),
            ("stats", Str, false),
            ("state_names", StrList, false),
            ("action_names", StrList, false),
            ("sessions", I64, false),
            ("frames", I64, false),
            ("valid_frames", I64, false),
            ("created_at_ms", I64, false),
        ],
        partition_by: vec![],
    }
}

/// The `snapshots` table: a name bound to the versions of the other tables.
pub fn snapshots_spec() -> TableSpec {
    use ColumnType::*;
    TableSpec {
        name: "snapshots",
        columns: vec![
            ("name", Str, false),
            ("created_at_ms", I64, false),
            ("sessions_version", I64, false),
            ("frames_version", I64, false),
            ("labels_version", I64, true),
            // Null in snapshots taken before `label_sets` existed.
            ("label_sets_version", I64, true),
        ],
        partition_by: vec![],
    }
}

impl TableSpec {
    /// The Delta schema fields.
    pub fn delta_fields(&self) -> Vec<StructField> {
        self.columns
            .iter()
            .map(|&(name, ty, nullable)| {
                let dt = match ty {
                    ColumnType::Str => DataType::STRING,
                    ColumnType::I64 => DataType::LONG,
                    ColumnType::I32 => DataType::INTEGER,
                    ColumnType::F64 => DataType::DOUBLE,
                    ColumnType::Bool => DataType::BOOLEAN,
                    ColumnType::Bin => DataType::BINARY,
                    ColumnType::StrList => {
                        DataType::Array(Box::new(ArrayType::new(DataType::STRING, true)))
                    }
                    ColumnType::F64List => {
                        DataType::Array(Box::new(ArrayType::new(DataType::DOUBLE, true)))
                    }
                };
                StructField::new(name, dt, nullable)
            })
            .collect()
    }

    /// The column names, in order.
    pub fn names(&self) -> Vec<&'static str> {
        self.columns.iter().map(|c| c.0).collect()
    }

    /// A record batch of rows (each a value per column, in spec order), in the table's Arrow
    /// `schema` (the writer's, derived from the Delta schema). Columns are matched by name, so
    /// a table whose columns were laid out in another order (an older catalog, or columns
    /// added by schema evolution) takes the rows as they are; a column of the table the spec
    /// does not have is written null where it may be.
    pub fn batch(&self, rows: &[Vec<Value>], schema: SchemaRef) -> Result<RecordBatch> {
        let arrays = schema
            .fields()
            .iter()
            .map(
                |field| match self.columns.iter().position(|c| c.0 == field.name()) {
                    Some(c) => self.array(c, rows, &schema),
                    None if field.is_nullable() => {
                        Ok(new_null_array(field.data_type(), rows.len()))
                    }
                    None => Err(Error::Schema {
                        table: self.name,
                        column: "*",
                        reason: format!(
                            "the table's column {} is not nullable and unknown here",
                            field.name()
                        ),
                    }),
                },
            )
            .collect::<Result<Vec<ArrayRef>>>()?;
        RecordBatch::try_new(schema, arrays).map_err(|e| Error::Schema {
            table: self.name,
            column: "*",
            reason: e.to_string(),
        })
    }

    /// Column `c` of `rows` as an Arrow array: a value of another type, or a null where the
    /// column allows none, is an error naming the column; a non-finite float is stored null
    /// where the column allows it.
    fn array(&self, c: usize, rows: &[Vec<Value>], schema: &SchemaRef) -> Result<ArrayRef> {
        let (name, ty, nullable) = self.columns[c];
        let bad = |v: &Value| Error::Schema {
            table: self.name,
            column: name,
            reason: format!("value {v:?} for a {ty:?} column"),
        };
        let get = |r: &Vec<Value>| r.get(c).cloned().unwrap_or(Value::Null);
        // A scalar column: one value per row, or a null where the column allows it.
        macro_rules! scalars {
            ($builder:ty, $variant:ident) => {{
                let mut b = <$builder>::new();
                for r in rows {
                    match get(r) {
                        Value::$variant(x) => b.append_value(x),
                        Value::Null if nullable => b.append_null(),
                        v => return Err(bad(&v)),
                    }
                }
                Arc::new(b.finish()) as ArrayRef
            }};
        }
        // A list column's element field as the Delta schema has it.
        let element = |default: ArrowType| match schema
            .field_with_name(name)
            .map(|f| f.data_type().clone())
        {
            Ok(ArrowType::List(f)) => f.as_ref().clone(),
            _ => Field::new("element", default, true),
        };
        Ok(match ty {
            ColumnType::Str => scalars!(StringBuilder, Str),
            ColumnType::I64 => scalars!(Int64Builder, I64),
            ColumnType::I32 => scalars!(Int32Builder, I32),
            ColumnType::Bool => scalars!(BooleanBuilder, Bool),
            ColumnType::Bin => scalars!(BinaryBuilder, Bin),
            ColumnType::F64 => {
                let mut b = Float64Builder::new();
                for r in rows {
                    match get(r) {
                        Value::F64(x) if x.is_finite() => b.append_value(x),
                        Value::F64(_) | Value::Null if nullable => b.append_null(),
                        v => return Err(bad(&v)),
                    }
                }
                Arc::new(b.finish())
            }
            ColumnType::StrList => {
                let mut b =
                    ListBuilder::new(StringBuilder::new()).with_field(element(ArrowType::Utf8));
                for r in rows {
                    match get(r) {
                        Value::StrList(xs) => {
                            for x in xs {
                                b.values().append_value(x);
                            }
                            b.append(true);
                        }
                        v => return Err(bad(&v)),
                    }
                }
                Arc::new(b.finish())
            }
            ColumnType::F64List => {
                let mut b =
                    ListBuilder::new(Float64Builder::new()).with_field(element(ArrowType::Float64));
                for r in rows {
                    match get(r) {
                        Value::F64List(xs) => {
                            b.values().append_slice(&xs);
                            b.append(true);
                        }
                        v => return Err(bad(&v)),
                    }
                }
                Arc::new(b.finish())
            }
        })
    }
}
