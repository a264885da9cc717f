//! Both processes' histogram interval logs of a run, read back and summed per metric.

use std::collections::BTreeMap;
use std::path::Path;

use hdrhistogram::Histogram;
use plant::runtime::timing::{self, Metric, Role, Stats};

/// The whole-run histogram of every metric, by [`Metric::name`], of each process (empty where
/// its log could not be read).
#[derive(Debug, Default)]
pub struct ProcessHistograms {
    pub plant: BTreeMap<String, Histogram<u64>>,
    pub controller: BTreeMap<String, Histogram<u64>>,
}

impl ProcessHistograms {
    /// Reads `plant-histograms.hlog` and `controller-histograms.hlog` from `out_dir`.
    pub fn read(out_dir: &Path) -> Self {
        let read = |role| {
            timing::read_interval_log(&timing::histograms_path(out_dir, role)).unwrap_or_default()
        };
        Self {
            plant: read(Role::Plant),
            controller: read(Role::Controller),
        }
    }

    /// The plant's histogram of `metric`, if its log had one.
    pub fn plant(&self, metric: Metric) -> Option<&Histogram<u64>> {
        self.plant.get(metric.name())
    }

    /// The controller's histogram of `metric`, if its log had one.
    pub fn controller(&self, metric: Metric) -> Option<&Histogram<u64>> {
        self.controller.get(metric.name())
    }

    /// The percentiles of the plant's `metric` (empty without one).
    pub fn plant_stats(&self, metric: Metric) -> Stats {
        self.plant(metric).map(Stats::of).unwrap_or_default()
    }

    /// The percentiles of the controller's `metric` (empty without one).
    pub fn controller_stats(&self, metric: Metric) -> Stats {
        self.controller(metric).map(Stats::of).unwrap_or_default()
    }
}
