//! What a job is asked to do, parsed once: [`JobSpec`], the render settings plus the job's own
//! fields ([`JobFields`]: `tile_size`, `priority`, `frames`, and the scheduling constraints
//! `after`, `max_workers` and `requires`, [`Constraints`]). The HTTP API parses a
//! submission's `settings` part into it ([`JobSpec::parse`]); `hemifarm submit` builds one from
//! its flags and sends [`JobSpec::to_json`], so the client and the server read the same
//! fields the same way; the OpenAPI schema `SubmitSettings` is the two derived schemas side by
//! side (`http::types`).
//!
//! Stored: the render settings, the frame list and the constraints in the job record's settings text
//! ([`crate::job::settings_record`]), `tile_size` and `priority` in their own columns.
//!
//! The parse has two steps because serde's `flatten` and `deny_unknown_fields` do not mix:
//! the job's fields are taken out of the object first, then what is left must be
//! [`RenderSettings`], which refuses unknown fields.

use super::Constraints;
use crate::limits::{DEFAULT_TILE_SIZE, PRIORITY_RANGE, TILE_SIZE_RANGE};
use hemifarm_render::RenderSettings;
use hemifarm_render::frames::FrameList;
use serde::de::{DeserializeOwned, Error as _};
use serde::{Deserialize, Deserializer, Serialize};
use serde_json::{Map, Value};
use utoipa::ToSchema;
use utoipa::openapi::schema::{Object, ObjectBuilder, SchemaType, Type};

/// The job's own fields of a submission's `settings`, beside the render settings' fields: the
/// wire form, every field optional. [`JobSpec`] holds them checked, with defaults filled in.
/// (The schema's bounds are literals, as utoipa needs; a test holds them to `crate::limits`.)
#[derive(Clone, Debug, Default, PartialEq, Serialize, Deserialize, ToSchema)]
pub struct JobFields {
    /// Tile edge in pixels (default 32). The hemicache's image depends on it: match
    /// `hemifarm render --tile`.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    #[schema(minimum = 1, maximum = 4096)]
    pub tile_size: Option<u32>,
    /// Higher first; within a priority owners share the farm by weight (`serve --share`) (default 0).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    #[schema(minimum = -1000, maximum = 1000)]
    pub priority: Option<i64>,
    /// Frames of the scene's animation to render, one EXR each: "1-48", "1-48:2", "1,5,9".
    #[serde(default, skip_serializing_if = "Option::is_none", deserialize_with = "frames_text")]
    #[schema(schema_with = frames_schema)]
    pub frames: Option<String>,
    /// A URL told of each of the job's state changes by a signed POST (`crate::webhooks`): http
    /// or https, resolving to public addresses only unless `serve --webhook-allow-private`
    /// (refused with a 400 at submission otherwise).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    #[schema(max_length = 2048)]
    pub notify_url: Option<String>,
    /// Job ids this job runs after: it is `waiting` until every one is `done`, and fails
    /// (naming it) if one fails, is canceled or is deleted. Unknown ids are refused (400).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    #[schema(max_items = 1000)]
    pub after: Option<Vec<String>>,
    /// At most this many worker sessions hold this job's tiles at once (default: no limit).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    #[schema(minimum = 1)]
    pub max_workers: Option<u32>,
    /// Worker tags (`hemifarm-worker --tag`) a worker must hold, every one, to render this
    /// job; a job no connected worker can serve says so in its status (`unservable`).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    #[schema(max_items = 32)]
    pub requires: Option<Vec<String>>,
}

/// `frames` as text: a string, or a bare frame number (`7` is `"7"`).
fn frames_text<'de, D: Deserializer<'de>>(d: D) -> Result<Option<String>, D::Error> {
    match Value::deserialize(d)? {
        Value::Null => Ok(None),
        Value::String(s) => Ok(Some(s)),
        Value::Number(n) if n.is_u64() => Ok(Some(n.to_string())),
        other => Err(D::Error::custom(format!("frames {other} must be a string such as \"1-48\", \"1-48:2\" or \"1,5,9\""))),
    }
}

fn frames_schema() -> Object {
    ObjectBuilder::new()
        .schema_type(SchemaType::from_iter([Type::String, Type::Integer, Type::Null]))
        .description(Some(
            "Frames of the scene's animation to render, one EXR each: \"1-48\", \"1-48:2\", \"1,5,9\". One frame (\"7\" or 7) is the same as `frame`; `frames` and `frame` together are refused.",
        ))
        .build()
}

/// A job's settings, checked: what to render and how the farm schedules it.
#[derive(Clone, Debug, PartialEq)]
pub struct JobSpec {
    pub render: RenderSettings,
    /// Tile edge in pixels, within [`TILE_SIZE_RANGE`].
    pub tile_size: u32,
    /// Within [`PRIORITY_RANGE`].
    pub priority: i64,
    /// The frames when `frames` lists more than one (one frame becomes `render.frame`).
    pub frames: Option<FrameList>,
    /// The job's webhook, as given (its address is checked at submission, `crate::webhooks`).
    pub notify_url: Option<String>,
    /// `after`, `max_workers` and `requires`, checked.
    pub constraints: Constraints,
}

/// The longest `notify_url` accepted.
pub const MAX_NOTIFY_URL_LEN: usize = 2048;

/// Step one of [`JobSpec::parse`]: the job's fields taken out, the rest kept for step two.
#[derive(Deserialize)]
struct Split {
    #[serde(flatten)]
    job: JobFields,
    #[serde(flatten)]
    render: Map<String, Value>,
}

impl JobSpec {
    /// A submission's `settings` part (absent or blank: every default). The error is the
    /// message of the 422 the API answers with.
    pub fn parse(bytes: Option<&[u8]>) -> Result<JobSpec, String> {
        let v: Value = match bytes {
            None => Value::Object(Map::new()),
            Some(b) if b.iter().all(|c| c.is_ascii_whitespace()) => Value::Object(Map::new()),
            Some(b) => serde_json::from_slice(b).map_err(|e| format!("settings is not valid JSON: {e}"))?,
        };
        if !v.is_object() {
            return Err("settings must be a JSON object".into());
        }
        let split = Split::deserialize(&v).map_err(|e| format!("settings: {}", name_the_field::<JobFields>(&v, e)))?;
        let rest = Value::Object(split.render);
        let render = RenderSettings::deserialize(&rest).map_err(|e| format!("settings: {}", name_the_field::<RenderSettings>(&rest, e)))?;
        JobSpec::new(render, split.job)
    }

    /// Checks the fields and fills in their defaults.
    pub fn new(render: RenderSettings, job: JobFields) -> Result<JobSpec, String> {
        let mut render = render;
        render.validate().map_err(|e| format!("settings: {e}"))?;
        let tile_size = job.tile_size.unwrap_or(DEFAULT_TILE_SIZE);
        if !TILE_SIZE_RANGE.contains(&tile_size) {
            return Err(format!("tile_size {tile_size} must be an integer in {TILE_SIZE_RANGE:?}"));
        }
        let priority = job.priority.unwrap_or(0);
        if !PRIORITY_RANGE.contains(&priority) {
            return Err(format!("priority {priority} must be an integer in {PRIORITY_RANGE:?}"));
        }
        let frames = match job.frames.as_deref().map(FrameList::parse) {
            None => None,
            Some(Err(e)) => return Err(format!("settings: frames: {e}")),
            Some(Ok(_)) if render.frame.is_some() => {
                return Err("settings: frames and frame both given; give frames (a list) or frame (one frame)".into());
            }
            // One frame is a job of one frame, exactly as `frame` N.
            Some(Ok(list)) if list.len() == 1 => {
                render.frame = Some(list.frames()[0]);
                None
            }
            Some(Ok(list)) => Some(list),
        };
        let notify_url = job.notify_url;
        if notify_url.as_ref().is_some_and(|u| u.len() > MAX_NOTIFY_URL_LEN) {
            return Err(format!("settings: notify_url is longer than {MAX_NOTIFY_URL_LEN} bytes"));
        }
        let constraints = Constraints::new(job.after, job.max_workers, job.requires)?;
        Ok(JobSpec { render, tile_size, priority, frames, notify_url, constraints })
    }

    /// The job's fields in their wire form.
    pub fn fields(&self) -> JobFields {
        let frames = self.frames.as_ref().map(|f| f.frames().iter().map(u32::to_string).collect::<Vec<_>>().join(","));
        let c = &self.constraints;
        let after = if c.after.is_empty() { None } else { Some(c.after.clone()) };
        let requires = if c.requires.is_empty() { None } else { Some(c.requires.clone()) };
        JobFields {
            tile_size: Some(self.tile_size),
            priority: Some(self.priority),
            frames,
            notify_url: self.notify_url.clone(),
            after,
            max_workers: c.max_workers,
            requires,
        }
    }

    /// The `settings` part that [`JobSpec::parse`] reads back as this spec.
    pub fn to_json(&self) -> serde_json::Result<Value> {
        let mut v = serde_json::to_value(&self.render)?;
        if let (Value::Object(obj), Value::Object(job)) = (&mut v, serde_json::to_value(self.fields())?) {
            obj.extend(job);
        }
        Ok(v)
    }

    /// Every frame this job renders: the list, else the one `frame` (None: the rest pose).
    pub fn frame_list(&self) -> Option<FrameList> {
        self.frames.clone().or_else(|| self.render.frame.map(FrameList::single))
    }
}

/// A deserialisation error, prefixed with the field it is about: serde's type errors
/// ("invalid type: string \"NaN\", expected f64") do not say, so each field is tried alone
/// and the first one that fails by itself is named.
fn name_the_field<T: DeserializeOwned>(v: &Value, e: serde_json::Error) -> String {
    let Some(obj) = v.as_object() else {
        return e.to_string();
    };
    for (k, x) in obj {
        let alone = Value::Object([(k.clone(), x.clone())].into_iter().collect());
        if let Err(e) = serde_json::from_value::<T>(alone) {
            return if e.to_string().contains(&format!("`{k}`")) { e.to_string() } else { format!("{k}: {e}") };
        }
    }
    e.to_string()
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn settings_take_job_fields_and_refuse_unknown_ones() {
        let s = JobSpec::parse(Some(br#"{"width":64,"spp":2,"tile_size":16,"priority":5}"#)).unwrap();
        assert_eq!((s.render.width, s.render.spp(), s.tile_size, s.priority), (Some(64), 2, 16, 5));
        let e = JobSpec::parse(Some(br#"{"sppp":2}"#)).unwrap_err();
        assert!(e.contains("sppp"), "{e}");
        for bad in [&br#"{"tile_size":0}"#[..], br#"{"tile_size":4294967312}"#, br#"{"priority":1001}"#, b"[1]", b"{", br#"{"spp":0}"#] {
            assert!(JobSpec::parse(Some(bad)).is_err(), "{}", String::from_utf8_lossy(bad));
        }
        let e = JobSpec::parse(Some(br#"{"tile_size":"big"}"#)).unwrap_err();
        assert!(e.contains("tile_size"), "{e}");
        let e = JobSpec::parse(Some(br#"{"priority":1.5}"#)).unwrap_err();
        assert!(e.contains("priority"), "{e}");
        let d = JobSpec::parse(None).unwrap();
        assert_eq!((d.render, d.tile_size, d.priority, d.frames), (RenderSettings::default(), DEFAULT_TILE_SIZE, 0, None));
        assert!(d.constraints.is_empty());
        assert_eq!(JobSpec::parse(Some(b"  \n")).unwrap().tile_size, DEFAULT_TILE_SIZE);
    }

    #[test]
    fn frames_parse_once_and_one_frame_is_frame() {
        let s = JobSpec::parse(Some(br#"{"frames": "1-9:4"}"#)).unwrap();
        assert_eq!(s.frames.as_ref().unwrap().frames(), &[1, 5, 9]);
        for one in [&br#"{"frames": "7"}"#[..], br#"{"frames": 7}"#] {
            let s = JobSpec::parse(Some(one)).unwrap();
            assert_eq!((s.frames, s.render.frame), (None, Some(7)));
        }
        for bad in [r#"{"frames": "5-1"}"#, r#"{"frames": "0:0"}"#, r#"{"frames": [1]}"#, r#"{"frames": "1-3", "frame": 2}"#] {
            let e = JobSpec::parse(Some(bad.as_bytes())).unwrap_err();
            assert!(e.contains("frames"), "{bad}: {e}");
        }
    }

    #[test]
    fn constraints_are_checked_and_repeats_dropped() {
        let s = JobSpec::parse(Some(br#"{"after":["ab12","cd34","ab12"],"max_workers":2}"#)).unwrap();
        assert_eq!((s.constraints.after.as_slice(), s.constraints.max_workers), (&["ab12".to_string(), "cd34".to_string()][..], Some(2)));
        for (bad, names) in [
            (r#"{"after":["../x"]}"#, "after"),
            (r#"{"after":"ab12"}"#, "after"),
            (r#"{"max_workers":0}"#, "max_workers"),
            (r#"{"requires":["a b"]}"#, "requires"),
        ] {
            let e = JobSpec::parse(Some(bad.as_bytes())).unwrap_err();
            assert!(e.contains(names), "{bad}: {e}");
        }
    }

    #[test]
    fn a_spec_survives_its_own_json() {
        for text in [
            r#"{"width":64,"tile_size":16,"priority":-3,"frames":"2-8:3"}"#,
            r#"{"method":"hemicache","frame":4}"#,
            r#"{"after":["ab12","cd34"],"max_workers":3,"requires":["bigmem","gpu"]}"#,
            "{}",
        ] {
            let spec = JobSpec::parse(Some(text.as_bytes())).unwrap();
            let back = JobSpec::parse(Some(spec.to_json().unwrap().to_string().as_bytes())).unwrap();
            assert_eq!(back, spec, "{text}");
        }
    }
}
