//! Bounds on the work one scene may ask of the loader, so validating a submission costs time
//! and memory linear in what is accepted, whatever the file's shape.
//!
//! glTF nodes form a graph, not a tree: a node listed as the child of several parents (or
//! twice by one parent) is instanced once per path to it, so a few kilobytes of JSON can
//! describe 2^21 mesh instances or 2^22 lights. The loader counts every *visit* of the walk
//! against these limits as it goes and stops at the first one exceeded, naming the limit and the
//! node where it was crossed; a node that is its own ancestor (a cycle) is an error at once.
//!
//! Before any geometry is read, [`check_expansion`] counts what each node's subtree expands to
//! with one pass over the node graph (each node and edge once, memoised), so a file that asks for
//! too much is refused in time linear in its size, before it costs memory; the walk's own counts
//! are the backstop.

use super::SceneError;
use std::time::{Duration, Instant};

/// The most triangles a scene may have by default (summed over every mesh instance): the one
/// definition behind [`Limits::default`], `LoadOptions::default` and the coordinator's
/// submission limit.
pub const DEFAULT_MAX_TRIANGLES: u64 = 20_000_000;

/// The limits checked while a scene loads. [`Limits::default`] is generous for real scenes
/// (a million node instances, twenty million triangles) and refuses amplification in well
/// under a second.
#[derive(Clone, Debug)]
pub struct Limits {
    /// Node visits of the depth-first walk, counting a node once per path that reaches it.
    pub max_node_instances: u64,
    /// Instances of punctual lights (KHR_lights_punctual), counted per visit.
    pub max_lights: u64,
    /// Instances of camera nodes, counted per visit.
    pub max_cameras: u64,
    /// Triangles summed over every mesh instance, counted before zero-area ones are dropped
    /// (those cost work too).
    pub max_triangles: u64,
    /// Bytes of accessor data read (POSITION and indices), each accessor once.
    pub max_accessor_bytes: u64,
    /// Nesting depth of the node hierarchy.
    pub max_depth: usize,
    /// Wall-clock budget for the walk over the nodes; `None` for no budget.
    pub max_load_time: Option<Duration>,
}

impl Default for Limits {
    fn default() -> Self {
        Limits {
            max_node_instances: 1_000_000,
            max_lights: 65_536,
            max_cameras: 4_096,
            max_triangles: DEFAULT_MAX_TRIANGLES,
            max_accessor_bytes: 2 << 30,
            max_depth: 256,
            max_load_time: Some(Duration::from_secs(120)),
        }
    }
}

/// Where a limit was crossed: the node being visited, if any.
pub(super) struct At<'a> {
    pub node: usize,
    pub name: &'a str,
}

/// Running totals of one load, checked against [`Limits`] on every increment.
pub(super) struct Budget<'l> {
    limits: &'l Limits,
    started: Instant,
    pub node_instances: u64,
    pub lights: u64,
    pub cameras: u64,
    pub triangles: u64,
    pub accessor_bytes: u64,
}

impl<'l> Budget<'l> {
    pub fn new(limits: &'l Limits) -> Self {
        Budget { limits, started: Instant::now(), node_instances: 0, lights: 0, cameras: 0, triangles: 0, accessor_bytes: 0 }
    }

    fn exceeded(at: &At, what: &str, limit_name: &str, limit: u64) -> SceneError {
        SceneError::TooLarge(format!(
            "node {} ({}): more than {limit} {what} (limit {limit_name}; a node reached through several parents counts once per path)",
            at.node, at.name
        ))
    }

    /// One more visit of a node; also where the wall-clock budget is checked.
    pub fn visit(&mut self, at: &At) -> Result<(), SceneError> {
        self.node_instances += 1;
        if self.node_instances > self.limits.max_node_instances {
            return Err(Self::exceeded(at, "node instances", "max_node_instances", self.limits.max_node_instances));
        }
        // Reading the clock on every visit would dominate a walk of cheap nodes.
        if self.node_instances % 1024 == 0 {
            self.check_time(at)?;
        }
        Ok(())
    }

    pub fn check_time(&self, at: &At) -> Result<(), SceneError> {
        if let Some(max) = self.limits.max_load_time {
            if self.started.elapsed() > max {
                return Err(SceneError::TooLarge(format!(
                    "node {} ({}): loading took longer than {:.0} s (limit max_load_time)",
                    at.node,
                    at.name,
                    max.as_secs_f64()
                )));
            }
        }
        Ok(())
    }

    pub fn light(&mut self, at: &At) -> Result<(), SceneError> {
        self.lights += 1;
        if self.lights > self.limits.max_lights {
            return Err(Self::exceeded(at, "light instances", "max_lights", self.limits.max_lights));
        }
        Ok(())
    }

    pub fn camera(&mut self, at: &At) -> Result<(), SceneError> {
        self.cameras += 1;
        if self.cameras > self.limits.max_cameras {
            return Err(Self::exceeded(at, "camera instances", "max_cameras", self.limits.max_cameras));
        }
        Ok(())
    }

    /// `n` more triangles about to be expanded for one mesh instance.
    pub fn triangles(&mut self, at: &At, n: u64) -> Result<(), SceneError> {
        self.triangles = self.triangles.saturating_add(n);
        if self.triangles > self.limits.max_triangles {
            return Err(Self::exceeded(at, "triangles over all mesh instances", "max_triangles", self.limits.max_triangles));
        }
        Ok(())
    }

    /// `n` more bytes of one accessor about to be read.
    pub fn accessor_bytes(&mut self, accessor: usize, n: u64) -> Result<(), SceneError> {
        self.accessor_bytes = self.accessor_bytes.saturating_add(n);
        if self.accessor_bytes > self.limits.max_accessor_bytes {
            return Err(SceneError::TooLarge(format!(
                "accessor {accessor}: reading it would take the accessor data past {} bytes (limit max_accessor_bytes)",
                self.limits.max_accessor_bytes
            )));
        }
        Ok(())
    }

    pub fn max_depth(&self) -> usize {
        self.limits.max_depth
    }
}

/// What a subtree of the node graph expands to, each count saturating.
#[derive(Clone, Copy, Default)]
struct Expansion {
    instances: u64,
    triangles: u64,
    lights: u64,
    cameras: u64,
}

impl Expansion {
    fn add(&mut self, o: &Expansion) {
        self.instances = self.instances.saturating_add(o.instances);
        self.triangles = self.triangles.saturating_add(o.triangles);
        self.lights = self.lights.saturating_add(o.lights);
        self.cameras = self.cameras.saturating_add(o.cameras);
    }

    /// The first limit this expansion exceeds, as (what, limit name, limit, count).
    fn over(&self, l: &Limits) -> Option<(&'static str, &'static str, u64, u64)> {
        [
            ("node instances", "max_node_instances", l.max_node_instances, self.instances),
            ("triangles over all mesh instances", "max_triangles", l.max_triangles, self.triangles),
            ("light instances", "max_lights", l.max_lights, self.lights),
            ("camera instances", "max_cameras", l.max_cameras, self.cameras),
        ]
        .into_iter()
        .find(|&(_, _, limit, n)| n > limit)
    }
}

/// Triangles a mesh asks for, from its accessors' declared counts (no data is read).
fn mesh_triangles(mesh: &gltf::Mesh) -> u64 {
    mesh.primitives()
        .filter(|p| p.mode() == gltf::mesh::Mode::Triangles)
        .map(|p| match (p.indices(), p.get(&gltf::Semantic::Positions)) {
            (Some(i), _) => i.count() as u64 / 3,
            (None, Some(pos)) => pos.count() as u64 / 3,
            (None, None) => 0,
        })
        .sum()
}

/// Refuses a scene whose node graph expands past `limits` (counting a node once per path to it),
/// has a cycle, or nests deeper than `max_depth`. Costs one visit per node and per child link.
pub(super) fn check_expansion(doc: &gltf::Document, scene: &gltf::Scene, limits: &Limits) -> Result<(), SceneError> {
    let nodes: Vec<gltf::Node> = doc.nodes().collect();
    let kids: Vec<Vec<usize>> = nodes.iter().map(|n| n.children().map(|c| c.index()).collect()).collect();
    let label = |i: usize| format!("node {i} ({})", nodes[i].name().unwrap_or("unnamed"));
    // Per node: None = not met, Some(None) = on the current path, Some(Some(e)) = done.
    let mut memo: Vec<Option<Option<Expansion>>> = vec![None; nodes.len()];
    // Subtree height below each finished node, for the depth limit.
    let mut height = vec![0usize; nodes.len()];
    let mut total = Expansion::default();
    for root in scene.nodes() {
        // Iterative post-order: (node, index of the next child to look at).
        let mut stack: Vec<(usize, usize)> = vec![(root.index(), 0)];
        if memo[root.index()].is_none() {
            memo[root.index()] = Some(None);
        }
        while let Some(&mut (n, ref mut next)) = stack.last_mut() {
            if let Some(Some(_)) = memo[n] {
                stack.pop();
                continue;
            }
            let child = kids[n].get(*next).copied();
            *next += 1;
            match child {
                Some(c) => match memo[c] {
                    None => {
                        if stack.len() > limits.max_depth {
                            return Err(SceneError::TooLarge(format!(
                                "{}: the node hierarchy is deeper than {} levels (limit max_depth)",
                                label(c),
                                limits.max_depth
                            )));
                        }
                        memo[c] = Some(None);
                        stack.push((c, 0));
                    }
                    Some(None) => {
                        return Err(SceneError::Node {
                            node: c,
                            name: nodes[c].name().unwrap_or("unnamed").to_string(),
                            msg: format!("is its own ancestor (a child of node {n}): the node hierarchy has a cycle"),
                        });
                    }
                    // Met before on another path: its subtree is counted; its depth here still matters.
                    Some(Some(_)) => {
                        if stack.len() + height[c] > limits.max_depth {
                            return Err(SceneError::TooLarge(format!(
                                "{}: the node hierarchy is deeper than {} levels through it (limit max_depth)",
                                label(c),
                                limits.max_depth
                            )));
                        }
                    }
                },
                None => {
                    let node = &nodes[n];
                    let mut e = Expansion {
                        instances: 1,
                        triangles: node.mesh().map(|m| mesh_triangles(&m)).unwrap_or(0),
                        lights: node.light().is_some() as u64,
                        cameras: node.camera().is_some() as u64,
                    };
                    let mut h = 0;
                    for &c in &kids[n] {
                        if let Some(Some(ce)) = &memo[c] {
                            e.add(ce);
                        }
                        h = h.max(height[c] + 1);
                    }
                    if h > limits.max_depth {
                        return Err(SceneError::TooLarge(format!(
                            "{}: the node hierarchy below it is deeper than {} levels (limit max_depth)",
                            label(n),
                            limits.max_depth
                        )));
                    }
                    // The smallest subtree over a limit names the node where the amplification is.
                    if let Some((what, name, limit, count)) = e.over(limits) {
                        return Err(SceneError::TooLarge(format!(
                            "{}: its subtree expands to {count} {what}, more than {limit} (limit {name}; a node reached through several parents counts once per path)",
                            label(n)
                        )));
                    }
                    height[n] = h;
                    memo[n] = Some(Some(e));
                    stack.pop();
                }
            }
        }
        if let Some(Some(e)) = &memo[root.index()] {
            total.add(e);
        }
        if let Some((what, name, limit, count)) = total.over(limits) {
            return Err(SceneError::TooLarge(format!(
                "the scene expands to {count} {what}, more than {limit} (limit {name}), reached at root {}",
                label(root.index())
            )));
        }
    }
    Ok(())
}
