//! Scenes handed from the coordinator to the workers of the same process (the embedded
//! default, `hemifarm serve`): the coordinator has already loaded the scene, and built its
//! BVHs, to validate a submission; the in-process workers take that scene instead of fetching
//! the bytes back from the coordinator and loading them again. A scene is offered under the key
//! a worker looks it up by (content hash, camera, frame, fps) and taken by the first worker
//! that needs it (it then lives in that worker's own cache); at most [`OFFERED_SCENES`] wait
//! here, the oldest dropped first, so a farm whose jobs go to remote workers holds no more.
//!
//! The scene is the one a worker would load: the same bytes through the same loader with the
//! same camera and frame (the coordinator's triangle limit only refuses scenes, it does not
//! change one), so the tiles are the same bits (ARCHITECTURE.md invariant 1).

use hemifarm_render::scene::{FrameTime, Scene};
use std::collections::VecDeque;
use std::sync::{Arc, Mutex};

/// Offered scenes kept at most (the oldest goes first).
pub const OFFERED_SCENES: usize = 4;

/// (content hash, camera, frame, fps bits): the worker's scene cache key.
pub type SceneKey = (String, Option<u32>, Option<u32>, Option<u32>);

/// The key of scene `hash` loaded with `camera` at `at`.
pub fn key(hash: &str, camera: Option<u32>, at: FrameTime) -> SceneKey {
    (hash.to_string(), camera, at.frame, at.fps.map(f32::to_bits))
}

static OFFERED: Mutex<VecDeque<(SceneKey, Arc<Scene>)>> = Mutex::new(VecDeque::new());

/// Offers a loaded scene to this process's workers.
pub fn offer(key: SceneKey, scene: Arc<Scene>) {
    let mut q = OFFERED.lock().unwrap_or_else(|e| e.into_inner());
    q.retain(|(k, _)| *k != key);
    while q.len() >= OFFERED_SCENES {
        q.pop_front();
    }
    q.push_back((key, scene));
}

/// Takes the scene offered under `key`, if any.
pub fn take(key: &SceneKey) -> Option<Arc<Scene>> {
    let mut q = OFFERED.lock().unwrap_or_else(|e| e.into_inner());
    let i = q.iter().position(|(k, _)| k == key)?;
    q.remove(i).map(|(_, s)| s)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn an_offered_scene_is_taken_once_and_the_oldest_make_room() {
        let scene = Arc::new(
            Scene::from_gltf_slice_frame(include_bytes!("../../tests/scenes/tiny.gltf"), None, &Default::default(), FrameTime::default())
                .unwrap(),
        );
        let at = FrameTime::default();
        offer(key("h-taken", None, at), scene.clone());
        assert!(take(&key("h-taken", Some(1), at)).is_none(), "another camera is another scene");
        assert!(Arc::ptr_eq(&take(&key("h-taken", None, at)).unwrap(), &scene));
        assert!(take(&key("h-taken", None, at)).is_none(), "taken once");
        for i in 0..=OFFERED_SCENES {
            offer(key(&format!("h-room-{i}"), None, at), scene.clone());
        }
        assert!(take(&key("h-room-0", None, at)).is_none(), "the oldest was dropped");
        assert!(take(&key(&format!("h-room-{OFFERED_SCENES}"), None, at)).is_some());
    }
}
