//! Building a label set into the catalog: its `labels` rows in one commit, then its
//! `label_sets` row, the commit point, under the labels writer lock; what a build that died
//! left (rows without their `label_sets` row, uncommitted files) this one clears first
//! (`Catalog::recover`, see `repair`).

use crate::catalog::{At, Catalog, Version, now_ms};
use crate::names::check_name;
use crate::records::LabelSet;
use crate::schema::{label_sets_spec, labels_spec};
use crate::{Error, Result};

impl Catalog {
    /// Appends label set `set`: its rows in one commit, then its `label_sets` row in another,
    /// the commit point (a build killed between leaves rows no mumi reader shows, and the
    /// next build removes them); refuses a name that exists. Returns the `labels` version
    /// holding the rows.
    pub fn append_label_set(&self, set: &LabelSet) -> Result<Version> {
        let name = &set.header.name;
        check_name("label set", name)?;
        // What dead writers left goes first (a killed build's rows and files), so outside
        // readers never see a retried set twice.
        self.recover()?;
        let _lock = self.writer_lock("labels")?;
        if self.label_sets(&At::Latest)?.iter().any(|s| s == name) {
            return Err(Error::LabelSetExists { name: name.clone() });
        }
        // Unique among builds: one process builds one set at a time, under the lock.
        let build_id = format!("{:x}-{}", now_ms(), std::process::id());
        self.rt.block_on(async {
            // A table written before `label_sets` existed may not take a null `stats`.
            let stats_on_rows = self.column_required("labels", "stats").await?;
            let rows: Vec<_> = set
                .rows
                .iter()
                .map(|r| r.values(&set.header, &build_id, stats_on_rows))
                .collect();
            let lv = self.append_rows(&labels_spec(), &rows, "label").await?;
            let head = set.info().values(&build_id, now_ms());
            self.append_rows(&label_sets_spec(), &[head], "label set")
                .await?;
            Ok(lv)
        })
    }
}
