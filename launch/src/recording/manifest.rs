//! The run manifest: one MCAP metadata record ([`MANIFEST`]) that says what was recorded and how
//! complete the recording is, as a string map.

use std::collections::BTreeMap;

/// Name of the manifest metadata record.
pub const MANIFEST: &str = "fracture-run-manifest";
/// `format` value of the manifest (v2: evolution samples may be in per-union form).
pub const FORMAT: &str = "fracture-recording-v2";
/// The earlier format, still read: its evolution samples are all per mass.
const FORMAT_V1: &str = "fracture-recording-v1";

/// The run manifest stored in the recording.
#[derive(Debug, Clone, Default, PartialEq)]
pub struct Manifest {
    /// The run id of the recorded run.
    pub run_id: String,
    /// The scenario file as given to the recorder.
    pub scenario_path: String,
    /// The scenario file's text (empty if the recorder was not told the file).
    pub scenario_text: String,
    /// The model header's scenario digest (hex).
    pub scenario_digest: String,
    /// The scenario's seed (from the model header).
    pub seed: u64,
    /// The launch file as given to the recorder.
    pub launch_file_path: String,
    /// The launch file's text (empty if none).
    pub launch_file_text: String,
    /// Version of the `launch` crate that recorded.
    pub recorder_version: String,
    /// Stream contract version.
    pub contract_version: u32,
    /// Physics step, seconds.
    pub time_step: f64,
    /// Frame period, steps.
    pub steps_per_frame: u32,
    /// Masses of the model.
    pub mass_count: u32,
    /// Entities of the model.
    pub entity_count: u32,
    /// Evolution functions recorded at every step the recorder saw (else frame steps only).
    pub every_step: bool,
    /// The producer's end-of-run sample was recorded.
    pub complete: bool,
    /// Frame steps recorded.
    pub frames: u64,
    /// Split events recorded.
    pub split_events: u64,
    /// Step of the last evolution sample recorded.
    pub last_step: u64,
    /// Frame steps the recorder did not see (it was not waited for).
    pub frames_missed: u64,
    /// The first frame step recorded: 0, or later when the recorder joined the run late (a
    /// resumed recording, or one whose split events all came from the splits stream's history).
    pub first_step: u64,
}

impl Manifest {
    /// The manifest as MCAP metadata.
    pub fn to_map(&self) -> BTreeMap<String, String> {
        let mut m = BTreeMap::new();
        let mut put = |k: &str, v: String| {
            m.insert(k.to_owned(), v);
        };
        put("format", FORMAT.to_owned());
        put("run_id", self.run_id.clone());
        put("scenario_path", self.scenario_path.clone());
        put("scenario_text", self.scenario_text.clone());
        put("scenario_digest", self.scenario_digest.clone());
        put("seed", self.seed.to_string());
        put("launch_file_path", self.launch_file_path.clone());
        put("launch_file_text", self.launch_file_text.clone());
        put("recorder_version", self.recorder_version.clone());
        put("iceoryx2_version", "0.10.0".to_owned());
        put("contract_version", self.contract_version.to_string());
        put("time_step", format!("{:e}", self.time_step));
        put("steps_per_frame", self.steps_per_frame.to_string());
        put("mass_count", self.mass_count.to_string());
        put("entity_count", self.entity_count.to_string());
        put("every_step", self.every_step.to_string());
        put("complete", self.complete.to_string());
        put("frames", self.frames.to_string());
        put("split_events", self.split_events.to_string());
        put("last_step", self.last_step.to_string());
        put("frames_missed", self.frames_missed.to_string());
        // Only in resumed recordings: a whole one's manifest (and bytes) stay as they were.
        if self.first_step > 0 {
            put("first_step", self.first_step.to_string());
        }
        m
    }

    /// Reads a manifest back; names the first missing or malformed key.
    pub fn from_map(m: &BTreeMap<String, String>) -> Result<Self, String> {
        let get = |k: &str| {
            m.get(k)
                .cloned()
                .ok_or_else(|| format!("the manifest has no `{k}`"))
        };
        fn parse<T: std::str::FromStr>(k: &str, v: String) -> Result<T, String> {
            v.parse()
                .map_err(|_| format!("manifest `{k}` = {v:?} is not a valid value"))
        }
        let format = get("format")?;
        if format != FORMAT && format != FORMAT_V1 {
            return Err(format!(
                "manifest format {format:?}: expected {FORMAT:?} (a recording written by another tool?)"
            ));
        }
        Ok(Self {
            run_id: get("run_id")?,
            scenario_path: get("scenario_path")?,
            scenario_text: get("scenario_text")?,
            scenario_digest: get("scenario_digest")?,
            seed: parse("seed", get("seed")?)?,
            launch_file_path: get("launch_file_path")?,
            launch_file_text: get("launch_file_text")?,
            recorder_version: get("recorder_version")?,
            contract_version: parse("contract_version", get("contract_version")?)?,
            time_step: parse("time_step", get("time_step")?)?,
            steps_per_frame: parse("steps_per_frame", get("steps_per_frame")?)?,
            mass_count: parse("mass_count", get("mass_count")?)?,
            entity_count: parse("entity_count", get("entity_count")?)?,
            every_step: parse("every_step", get("every_step")?)?,
            complete: parse("complete", get("complete")?)?,
            frames: parse("frames", get("frames")?)?,
            split_events: parse("split_events", get("split_events")?)?,
            last_step: parse("last_step", get("last_step")?)?,
            frames_missed: parse("frames_missed", get("frames_missed")?)?,
            // Absent from recordings made before resumed ones existed: they start at 0.
            first_step: m
                .get("first_step")
                .map_or(Ok(0), |v| parse("first_step", v.clone()))?,
        })
    }
}

/// Hex of a byte string.
pub fn hex(bytes: &[u8]) -> String {
    bytes.iter().map(|b| format!("{b:02x}")).collect()
}
