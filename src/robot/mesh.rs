//! Mesh collision geometry: `<mesh filename scale>` of a URDF collision element, read with
//! `mesh-loader` (STL binary and ASCII, COLLADA, OBJ), turned into convex pieces that the
//! whole-arm check queries exactly (parry3d's `ConvexPolyhedron` against every obstacle kind).
//!
//! **Hull or decomposition.** A mesh becomes its convex hull, which contains it: every distance
//! to the hull is a lower bound on the distance to the mesh, so a check that passes on the hull
//! passes on the mesh. A hull over-covers a concave link; where it does so badly, the mesh is
//! decomposed (parry's V-HACD, voxel resolutions [`VHACD_RESOLUTIONS`]) into convex pieces built
//! from the voxels it occupies. "Badly" is measured two ways (closed meshes only; an open mesh
//! has no inside and keeps its hull): the hull's volume more than [`OVER_COVER_MAX`] times the
//! mesh's, or the hull's surface reaching more than [`OVER_COVER_MAX_M`] past the mesh's
//! (`over_cover_m`: the farthest of points sampled on the hull's faces from the mesh's
//! surface). The second is what a check feels: a UR5's forearm hull holds only 1.55 × the
//! forearm but bulges 37 mm past it at the wrist end, where the wrist folds back to within a
//! few millimetres — a start MoveIt's mesh check accepts was "in self-collision" on the hull.
//! The pieces cover every voxel the surface or the interior touches, so their union still
//! contains the mesh (the over-cover is about one voxel, `extent / resolution`); the
//! decomposition is kept only when it is tighter than the hull — in volume (at most 0.9 × the
//! hull's) or in reach past the mesh (at most 0.8 × the hull's, measured on the pieces' faces
//! that lie outside the mesh). Two pieces whose joint hull is (nearly) their union are merged
//! ([`MERGE_SLACK`]): V-HACD cuts a box into several, each another narrow-phase query for
//! every check. (The over-cover of one voxel holds for the voxels; a piece's hull can bulge
//! further where a piece holds voxels of two arms of a concave corner.)
//!
//! **Cache.** Processing is a pure function of the mesh bytes, the scale and this module's
//! [`CACHE_VERSION`]; its result is cached on disk (`ARMPLAN_CACHE_DIR`, else
//! `$XDG_CACHE_HOME/armplan`, else `~/.cache/armplan`) under that key, so a restart does not
//! redo it. A cache that cannot be read or written is skipped (the geometry is then computed).
//!
//! Units: mesh coordinates are taken as metres (the ROS convention for URDF meshes), times the
//! element's `scale`; COLLADA `<unit>` is not applied (mesh-loader does not read it).

use std::path::{Path, PathBuf};

use nalgebra::{Isometry3, Point3, Vector3};

/// A convex piece of collision geometry in its link's frame (m): the hull's vertices and its
/// outward-oriented triangles.
#[derive(Debug, Clone, PartialEq)]
pub struct ConvexPiece {
    pub points: Vec<Point3<f64>>,
    pub triangles: Vec<[u32; 3]>,
}

impl ConvexPiece {
    /// Volume (m³) of the closed triangle surface (divergence theorem).
    pub fn volume_m3(&self) -> f64 {
        mesh_volume(&self.points, &self.triangles).abs()
    }

    /// Largest distance of a vertex from `origin` (m).
    pub fn extent_from(&self, origin: &Point3<f64>) -> f64 {
        self.points
            .iter()
            .map(|p| (p - origin).norm())
            .fold(0.0, f64::max)
    }
}

/// A triangle mesh: vertices and vertex-index triangles.
pub type TriangleMesh = (Vec<Point3<f64>>, Vec<[u32; 3]>);

/// A hull may hold at most this many times the mesh's volume before the mesh is decomposed.
pub const OVER_COVER_MAX: f64 = 1.6;

/// A hull whose surface reaches more than this past the mesh's (m) is decomposed: about a
/// fifth of a UR5 wrist's radius, and more than any link of the bundled arm's needs.
pub const OVER_COVER_MAX_M: f64 = 0.010;

/// Voxels along the longest side of a decomposed mesh's bounding box, coarsest first: a
/// finer one is tried when the pieces still reach more than [`OVER_COVER_MAX_M`] past the
/// mesh (48 left 19 mm of a UR5 forearm hull's 37; 96, about 5 mm voxels there, leaves 13),
/// and the pieces that reach least are kept.
pub const VHACD_RESOLUTIONS: [u32; 2] = [48, 96];

/// At most this many pieces per decomposed mesh.
pub const MAX_PIECES: u32 = 24;

/// Bumped whenever the processing changes, so stale cache entries are not used.
pub const CACHE_VERSION: u32 = 5;

/// Largest vertex coordinate accepted after scaling (m).
pub const MAX_EXTENT_M: f64 = 1000.0;

/// Triangles beyond this in one mesh file are refused (a collision mesh is meant to be coarse;
/// this bounds load time and memory).
pub const MAX_TRIANGLES: usize = 2_000_000;

/// How a mesh became convex pieces.
#[derive(Debug, Clone, PartialEq)]
pub struct Processed {
    /// In the mesh's own coordinates, scaled (not yet posed by the collision origin).
    pub pieces: Vec<ConvexPiece>,
    /// Triangles read from the file.
    pub triangles: usize,
    /// The mesh's volume (m³) when it is closed.
    pub mesh_volume_m3: Option<f64>,
    /// The convex hull's volume (m³).
    pub hull_volume_m3: f64,
    /// Whether the pieces are a decomposition (else the one hull).
    pub decomposed: bool,
}

/// Why a mesh could not become collision geometry.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum MeshError {
    #[error("cannot read `{file}`: {reason}")]
    Read { file: String, reason: String },
    #[error("`{file}` has no triangles")]
    Empty { file: String },
    #[error("`{file}` has {triangles} triangles, more than {MAX_TRIANGLES}")]
    TooLarge { file: String, triangles: usize },
    #[error("`{file}`: {reason}")]
    Degenerate { file: String, reason: String },
}

/// Reads the mesh file `path` (format from its extension and contents) and makes its convex
/// pieces, scaled by `scale` (module docs), using the disk cache when it can.
///
/// # Errors
/// [`MeshError`]: unreadable or unknown format, no triangles, too many, or flat (all points on
/// a plane or non-finite).
pub fn load(path: &Path, scale: [f64; 3]) -> Result<Processed, MeshError> {
    let file = path.display().to_string();
    let bytes = std::fs::read(path).map_err(|e| MeshError::Read {
        file: file.clone(),
        reason: e.to_string(),
    })?;
    let key = cache_key(&bytes, scale);
    if let Some(hit) = cache_dir().and_then(|d| read_cache(&d.join(&key))) {
        return Ok(hit);
    }
    let (points, triangles) = parse(path, &bytes)?;
    let processed = process(&file, &points, &triangles, scale)?;
    if let Some(dir) = cache_dir() {
        write_cache(&dir, &key, &processed);
    }
    Ok(processed)
}

/// The vertices and triangles of every mesh in the file, merged.
fn parse(path: &Path, bytes: &[u8]) -> Result<TriangleMesh, MeshError> {
    let file = path.display().to_string();
    let scene = mesh_loader::Loader::default()
        .merge_meshes(true)
        .load_from_slice(bytes, path)
        .map_err(|e| MeshError::Read {
            file: file.clone(),
            reason: e.to_string(),
        })?;
    let mut points = Vec::new();
    let mut triangles = Vec::new();
    for mesh in &scene.meshes {
        let base = points.len() as u32;
        points.extend(
            mesh.vertices
                .iter()
                .map(|v| Point3::new(f64::from(v[0]), f64::from(v[1]), f64::from(v[2]))),
        );
        for f in &mesh.faces {
            if f.iter().any(|&i| i as usize >= mesh.vertices.len()) {
                return Err(MeshError::Degenerate {
                    file,
                    reason: "a face names a vertex that does not exist".into(),
                });
            }
            triangles.push([base + f[0], base + f[1], base + f[2]]);
        }
    }
    if triangles.is_empty() {
        return Err(MeshError::Empty { file });
    }
    if triangles.len() > MAX_TRIANGLES {
        return Err(MeshError::TooLarge {
            file,
            triangles: triangles.len(),
        });
    }
    Ok((points, triangles))
}

/// The convex pieces of a triangle mesh (module docs), after scaling.
///
/// # Errors
/// [`MeshError::Degenerate`] for non-finite or flat geometry.
pub fn process(
    file: &str,
    points: &[Point3<f64>],
    triangles: &[[u32; 3]],
    scale: [f64; 3],
) -> Result<Processed, MeshError> {
    let degenerate = |reason: &str| MeshError::Degenerate {
        file: file.to_owned(),
        reason: reason.to_owned(),
    };
    if triangles.is_empty() {
        return Err(MeshError::Empty {
            file: file.to_owned(),
        });
    }
    let scaled: Vec<Point3<f64>> = points
        .iter()
        .map(|p| Point3::new(p.x * scale[0], p.y * scale[1], p.z * scale[2]))
        .collect();
    if scaled
        .iter()
        .any(|p| !p.coords.iter().all(|c| c.is_finite()))
    {
        return Err(degenerate("non-finite vertex coordinates"));
    }
    let (hull_points, hull_triangles) = parry3d_f64::transformation::try_convex_hull(&scaled)
        .map_err(|e| degenerate(&format!("no convex hull ({e:?}): the mesh is flat")))?;
    let hull = ConvexPiece {
        points: hull_points,
        triangles: hull_triangles,
    };
    let hull_volume_m3 = hull.volume_m3();
    if hull_volume_m3 <= 0.0 || hull.triangles.len() < 4 {
        return Err(degenerate(
            "the convex hull has no volume: the mesh is flat",
        ));
    }
    let mesh_volume_m3 =
        is_closed(&scaled, triangles).then(|| mesh_volume(&scaled, triangles).abs());
    let mut out = Processed {
        pieces: vec![hull],
        triangles: triangles.len(),
        mesh_volume_m3,
        hull_volume_m3,
        decomposed: false,
    };
    let Some(v) = mesh_volume_m3.filter(|v| *v > 0.0) else {
        return Ok(out);
    };
    let surface = Surface::new(&scaled, triangles);
    let bulky = hull_volume_m3 > OVER_COVER_MAX * v;
    let hull_reach_m = surface
        .as_ref()
        .map_or(0.0, |s| over_cover_m(&out.pieces, s, false));
    if !(bulky || hull_reach_m > OVER_COVER_MAX_M) {
        return Ok(out);
    }
    let mut best: Option<(f64, Vec<ConvexPiece>)> = None;
    for resolution in VHACD_RESOLUTIONS {
        let Some(pieces) = decompose(&scaled, triangles, resolution) else {
            continue;
        };
        let reach_m = surface
            .as_ref()
            .map_or(0.0, |s| over_cover_m(&pieces, s, true));
        if best.as_ref().is_none_or(|(r, _)| reach_m < *r) {
            best = Some((reach_m, pieces));
        }
        if reach_m <= OVER_COVER_MAX_M {
            break;
        }
    }
    if let Some((reach_m, pieces)) = best {
        let total: f64 = pieces.iter().map(ConvexPiece::volume_m3).sum();
        if total <= 0.9 * hull_volume_m3 || reach_m <= 0.8 * hull_reach_m {
            out.pieces = pieces;
            out.decomposed = true;
        }
    }
    Ok(out)
}

/// Sample points per piece face for [`over_cover_m`] (barycentric: the centroid, the edges'
/// midpoints and three points between), and at most this many faces in all (a coarser
/// sampling of a mesh with more).
const COVER_SAMPLES: [(f64, f64); 7] = [
    (1.0 / 3.0, 1.0 / 3.0),
    (0.5, 0.5),
    (0.5, 0.0),
    (0.0, 0.5),
    (0.25, 0.25),
    (0.5, 0.25),
    (0.25, 0.5),
];
const COVER_MAX_FACES: usize = 4_000;

/// A closed mesh's surface for distance and inside queries (parry's `TriMesh`, with its BVH).
struct Surface(parry3d_f64::shape::TriMesh);

impl Surface {
    fn new(points: &[Point3<f64>], triangles: &[[u32; 3]]) -> Option<Self> {
        parry3d_f64::shape::TriMesh::new(points.to_vec(), triangles.to_vec())
            .ok()
            .map(Self)
    }

    /// Distance (m) from `x` to the surface.
    fn distance_m(&self, x: &Point3<f64>) -> f64 {
        use parry3d_f64::query::PointQuery;
        let p = self.0.project_local_point(x, false);
        (p.point - x).norm()
    }

    /// Whether `x` is inside the closed surface: the parity of the crossings of a ray (in a
    /// direction no mesh of axis-aligned or symmetric faces meets edge-on), counted by casting
    /// again just past each hit; at most 256 crossings.
    fn contains(&self, x: &Point3<f64>) -> bool {
        use parry3d_f64::query::{Ray, RayCast};
        let dir = Vector3::new(0.573_1, 0.577_9, 0.581_3).normalize();
        let mut origin = *x;
        let mut crossings = 0;
        while crossings < 256 {
            let Some(toi) = self.0.cast_local_ray(&Ray::new(origin, dir), 1e3, false) else {
                break;
            };
            crossings += 1;
            origin += dir * (toi + 1e-9);
        }
        crossings % 2 == 1
    }
}

/// How far (m) the pieces' surfaces reach past the mesh's: the largest distance from the
/// mesh's surface of points sampled on the pieces' faces ([`COVER_SAMPLES`]); with
/// `skip_inside`, points inside the mesh are left out (a decomposition's cut faces lie inside
/// it; a hull's faces never do, and the test is skipped for them).
fn over_cover_m(pieces: &[ConvexPiece], surface: &Surface, skip_inside: bool) -> f64 {
    let faces: usize = pieces.iter().map(|p| p.triangles.len()).sum();
    let stride = faces.div_ceil(COVER_MAX_FACES).max(1);
    let mut reach: f64 = 0.0;
    for piece in pieces {
        for t in piece.triangles.iter().step_by(stride) {
            let [a, b, c] = t.map(|i| piece.points[i as usize]);
            for (u, v) in COVER_SAMPLES {
                let x = a + (b - a) * u + (c - a) * v;
                let d = surface.distance_m(&x);
                if d > reach && !(skip_inside && surface.contains(&x)) {
                    reach = d;
                }
            }
        }
    }
    reach
}

/// V-HACD into voxel-built convex pieces at `resolution` (module docs); `None` if it yields
/// nothing usable.
fn decompose(
    points: &[Point3<f64>],
    triangles: &[[u32; 3]],
    resolution: u32,
) -> Option<Vec<ConvexPiece>> {
    use parry3d_f64::transformation::vhacd::{VHACD, VHACDParameters};
    let params = VHACDParameters {
        resolution,
        max_convex_hulls: MAX_PIECES,
        ..VHACDParameters::default()
    };
    let result = std::panic::catch_unwind(|| {
        VHACD::decompose(&params, points, triangles, false).compute_convex_hulls(1)
    })
    .ok()?;
    let pieces: Vec<ConvexPiece> = result
        .into_iter()
        .filter(|(p, t)| p.len() >= 4 && t.len() >= 4)
        .map(|(points, triangles)| ConvexPiece { points, triangles })
        .filter(|p| p.volume_m3() > 0.0)
        .collect();
    (!pieces.is_empty()).then(|| merged(pieces))
}

/// Two pieces whose joint hull holds at most this much more than their volumes together are
/// one piece (the decomposition's last step).
pub const MERGE_SLACK: f64 = 0.01;

/// The pieces with every pair whose hull is (nearly) their union made one, greedily, the
/// tightest merge first: V-HACD splits a voxelised box into several boxes, each another
/// narrow-phase query for every check. The merged hull contains both pieces, so the union
/// still contains the mesh; it over-covers by at most [`MERGE_SLACK`] of their volume.
fn merged(mut pieces: Vec<ConvexPiece>) -> Vec<ConvexPiece> {
    loop {
        let mut best: Option<(f64, usize, usize, ConvexPiece)> = None;
        for i in 0..pieces.len() {
            for j in i + 1..pieces.len() {
                let (a, b) = (&pieces[i], &pieces[j]);
                let both: Vec<Point3<f64>> = a.points.iter().chain(&b.points).copied().collect();
                let Ok((points, triangles)) = parry3d_f64::transformation::try_convex_hull(&both)
                else {
                    continue;
                };
                let hull = ConvexPiece { points, triangles };
                let excess = hull.volume_m3() / (a.volume_m3() + b.volume_m3()) - 1.0;
                if excess <= MERGE_SLACK && best.as_ref().is_none_or(|(e, ..)| excess < *e) {
                    best = Some((excess, i, j, hull));
                }
            }
        }
        let Some((_, i, j, hull)) = best else {
            return pieces;
        };
        pieces.swap_remove(j);
        pieces[i] = hull;
    }
}

/// Signed volume enclosed by a triangle surface (positive for outward orientation).
fn mesh_volume(points: &[Point3<f64>], triangles: &[[u32; 3]]) -> f64 {
    triangles
        .iter()
        .map(|t| {
            let [a, b, c] = t.map(|i| points[i as usize].coords);
            a.dot(&b.cross(&c))
        })
        .sum::<f64>()
        / 6.0
}

/// Whether every edge (vertices welded by position) borders an even, non-zero number of
/// triangles: one closed surface, or closed components touching along edges (their volumes
/// add; overlapping components count twice, which only makes decomposition rarer).
fn is_closed(points: &[Point3<f64>], triangles: &[[u32; 3]]) -> bool {
    use std::collections::HashMap;
    let key = |p: &Point3<f64>| [p.x.to_bits(), p.y.to_bits(), p.z.to_bits()];
    let mut ids: HashMap<[u64; 3], u32> = HashMap::new();
    let welded: Vec<u32> = points
        .iter()
        .map(|p| {
            let n = ids.len() as u32;
            *ids.entry(key(p)).or_insert(n)
        })
        .collect();
    let mut edges: HashMap<(u32, u32), u32> = HashMap::new();
    for t in triangles {
        let [a, b, c] = t.map(|i| welded[i as usize]);
        if a == b || b == c || a == c {
            continue;
        }
        for (u, v) in [(a, b), (b, c), (c, a)] {
            *edges.entry((u.min(v), u.max(v))).or_insert(0) += 1;
        }
    }
    !edges.is_empty() && edges.values().all(|&n| n % 2 == 0)
}

/// The pieces posed by `origin` (the collision element's origin in the link frame).
pub fn posed(pieces: &[ConvexPiece], origin: &Isometry3<f64>) -> Vec<ConvexPiece> {
    pieces
        .iter()
        .map(|p| ConvexPiece {
            points: p.points.iter().map(|q| origin * q).collect(),
            triangles: p.triangles.clone(),
        })
        .collect()
}

/// Where `package://`, `file://` and relative mesh URIs are looked up.
#[derive(Debug, Clone, Default, PartialEq)]
pub struct Resolver {
    /// `--package-path` directories, searched first.
    pub package_paths: Vec<PathBuf>,
    /// `ROS_PACKAGE_PATH`'s directories, searched next.
    pub ros_package_path: Vec<PathBuf>,
}

impl Resolver {
    /// `package_paths` plus the `ROS_PACKAGE_PATH` of the environment.
    pub fn from_env(package_paths: Vec<PathBuf>) -> Resolver {
        let ros_package_path = std::env::var_os("ROS_PACKAGE_PATH")
            .map(|v| std::env::split_paths(&v).collect())
            .unwrap_or_default();
        Resolver {
            package_paths,
            ros_package_path,
        }
    }

    /// The file `uri` names, for a URDF in directory `urdf_dir` (`None`: embedded, no
    /// directory). `package://NAME/REST` is `DIR/NAME/REST` (or `DIR/REST` when `DIR` is
    /// itself named `NAME`) for the first `DIR` of the package paths, then `ROS_PACKAGE_PATH`,
    /// then the URDF's directory and its parents, where that file exists; `file://PATH` is
    /// `PATH`; anything else is a path relative to the URDF's directory.
    ///
    /// # Errors
    /// A message saying where it was looked for.
    pub fn resolve(&self, uri: &str, urdf_dir: Option<&Path>) -> Result<PathBuf, String> {
        if let Some(rest) = uri.strip_prefix("package://") {
            let (package, inner) = rest.split_once('/').unwrap_or((rest, ""));
            if package.is_empty() || inner.is_empty() {
                return Err(format!("`{uri}` is not package://NAME/PATH"));
            }
            let ancestors: Vec<PathBuf> = urdf_dir
                .map(|d| d.ancestors().map(Path::to_path_buf).collect())
                .unwrap_or_default();
            let roots = self
                .package_paths
                .iter()
                .chain(&self.ros_package_path)
                .chain(&ancestors);
            for root in roots {
                let mut candidates = vec![root.join(package).join(inner)];
                if root.file_name().is_some_and(|n| n == package) {
                    candidates.push(root.join(inner));
                }
                if let Some(found) = candidates.into_iter().find(|c| c.is_file()) {
                    return Ok(found);
                }
            }
            return Err(format!(
                "package `{package}` not found (searched --package-path {}, ROS_PACKAGE_PATH {} and the URDF's directory and its parents)",
                list(&self.package_paths),
                list(&self.ros_package_path),
            ));
        }
        let path = match uri.strip_prefix("file://") {
            Some(p) => PathBuf::from(p),
            None => match urdf_dir {
                Some(d) => d.join(uri),
                None => PathBuf::from(uri),
            },
        };
        if path.is_file() {
            Ok(path)
        } else {
            Err(format!("`{}` does not exist", path.display()))
        }
    }
}

fn list(paths: &[PathBuf]) -> String {
    if paths.is_empty() {
        "(none)".to_owned()
    } else {
        paths
            .iter()
            .map(|p| p.display().to_string())
            .collect::<Vec<_>>()
            .join(":")
    }
}

/// The cache directory (module docs), `None` when no home is known.
pub fn cache_dir() -> Option<PathBuf> {
    if let Some(d) = std::env::var_os("ARMPLAN_CACHE_DIR") {
        return (!d.is_empty()).then(|| PathBuf::from(d));
    }
    if let Some(d) = std::env::var_os("XDG_CACHE_HOME").filter(|d| !d.is_empty()) {
        return Some(PathBuf::from(d).join("armplan"));
    }
    std::env::var_os("HOME").map(|h| PathBuf::from(h).join(".cache").join("armplan"))
}

/// A 64-bit FNV-1a content key of `bytes`, with their length (a cache key, not a security
/// boundary: cache entries are validated when read).
pub fn content_key(bytes: &[u8]) -> String {
    let mut h: u64 = 0xcbf2_9ce4_8422_2325;
    for &b in bytes {
        h ^= u64::from(b);
        h = h.wrapping_mul(0x0000_0100_0000_01b3);
    }
    format!("{h:016x}-{}", bytes.len())
}

fn cache_key(bytes: &[u8], scale: [f64; 3]) -> String {
    let mut keyed = Vec::with_capacity(bytes.len() + 28);
    keyed.extend_from_slice(&CACHE_VERSION.to_le_bytes());
    for s in scale {
        keyed.extend_from_slice(&s.to_le_bytes());
    }
    keyed.extend_from_slice(bytes);
    format!("mesh-{}.json", content_key(&keyed))
}

/// Writes `bytes` to `dir/key` through a temporary file and a rename, so a concurrent reader
/// never sees half a file; failures only skip the cache.
pub fn write_atomically(dir: &Path, key: &str, bytes: &[u8]) {
    let tmp = dir.join(format!("{key}.{}.tmp", std::process::id()));
    let ok = std::fs::create_dir_all(dir).is_ok() && std::fs::write(&tmp, bytes).is_ok();
    if !ok || std::fs::rename(&tmp, dir.join(key)).is_err() {
        let _ = std::fs::remove_file(&tmp);
        tracing::debug!(dir = %dir.display(), "cache entry not written");
    }
}

type CachedPiece = (Vec<[f64; 3]>, Vec<[u32; 3]>);

#[derive(serde::Serialize, serde::Deserialize)]
struct CacheEntry {
    /// (vertices, triangles) per piece.
    pieces: Vec<CachedPiece>,
    triangles: usize,
    mesh_volume_m3: Option<f64>,
    hull_volume_m3: f64,
    decomposed: bool,
}

fn read_cache(path: &Path) -> Option<Processed> {
    let text = std::fs::read(path).ok()?;
    let e: CacheEntry = serde_json::from_slice(&text).ok()?;
    let pieces: Vec<ConvexPiece> = e
        .pieces
        .into_iter()
        .map(|(p, triangles)| ConvexPiece {
            points: p.into_iter().map(Point3::from).collect(),
            triangles,
        })
        .collect();
    let valid = !pieces.is_empty()
        && pieces.iter().all(|p| {
            p.points.len() >= 4
                && p.points
                    .iter()
                    .all(|q| q.coords.iter().all(|c| c.is_finite()))
                && p.triangles
                    .iter()
                    .all(|t| t.iter().all(|&i| (i as usize) < p.points.len()))
        });
    valid.then_some(Processed {
        pieces,
        triangles: e.triangles,
        mesh_volume_m3: e.mesh_volume_m3,
        hull_volume_m3: e.hull_volume_m3,
        decomposed: e.decomposed,
    })
}

fn write_cache(dir: &Path, key: &str, p: &Processed) {
    let entry = CacheEntry {
        pieces: p
            .pieces
            .iter()
            .map(|c| {
                (
                    c.points.iter().map(|q| [q.x, q.y, q.z]).collect(),
                    c.triangles.clone(),
                )
            })
            .collect(),
        triangles: p.triangles,
        mesh_volume_m3: p.mesh_volume_m3,
        hull_volume_m3: p.hull_volume_m3,
        decomposed: p.decomposed,
    };
    if let Ok(text) = serde_json::to_vec(&entry) {
        write_atomically(dir, key, &text);
    }
}

/// A box mesh (12 outward triangles) of half-extents `h` centred at `c`: test geometry and
/// the building block of the self-modelled test robots.
pub fn box_mesh(c: Vector3<f64>, h: Vector3<f64>) -> TriangleMesh {
    let points = (0..8)
        .map(|i| {
            let s = |bit: u32| if i & bit != 0 { 1.0 } else { -1.0 };
            Point3::from(c + Vector3::new(s(1) * h.x, s(2) * h.y, s(4) * h.z))
        })
        .collect();
    let triangles = vec![
        [0, 2, 1],
        [1, 2, 3],
        [4, 5, 6],
        [5, 7, 6],
        [0, 1, 4],
        [1, 5, 4],
        [2, 6, 3],
        [3, 6, 7],
        [0, 4, 2],
        [2, 4, 6],
        [1, 3, 5],
        [3, 7, 5],
    ];
    (points, triangles)
}

#[cfg(test)]
mod tests {
    use super::*;

    fn l_shape() -> TriangleMesh {
        // Two boxes sharing no faces but touching along an edge region would not be closed as
        // one surface; an L as two closed boxes is two closed components: still closed.
        let (mut p, mut t) = box_mesh(Vector3::new(0.1, 0.0, 0.0), Vector3::new(0.1, 0.02, 0.02));
        let (p2, t2) = box_mesh(
            Vector3::new(-0.02, 0.0, 0.12),
            Vector3::new(0.02, 0.02, 0.1),
        );
        let base = p.len() as u32;
        p.extend(p2);
        t.extend(t2.into_iter().map(|f| f.map(|i| i + base)));
        (p, t)
    }

    #[test]
    fn a_box_is_its_own_hull_with_its_volume() {
        let (p, t) = box_mesh(Vector3::zeros(), Vector3::new(0.1, 0.2, 0.3));
        let out = process("box", &p, &t, [1.0; 3]).expect("box");
        assert!(!out.decomposed);
        assert_eq!(out.pieces.len(), 1);
        let v = 0.2 * 0.4 * 0.6;
        assert!((out.hull_volume_m3 - v).abs() < 1e-12);
        assert!((out.mesh_volume_m3.expect("closed") - v).abs() < 1e-12);
        // Scale applies per axis.
        let out = process("box", &p, &t, [2.0, 1.0, 0.5]).expect("box");
        assert!((out.hull_volume_m3 - v).abs() < 1e-12);
    }

    #[test]
    fn a_badly_over_covered_l_is_decomposed_and_still_contains_the_mesh() {
        let (p, t) = l_shape();
        let out = process("l", &p, &t, [1.0; 3]).expect("L");
        let mesh = out.mesh_volume_m3.expect("closed");
        assert!(out.hull_volume_m3 > OVER_COVER_MAX * mesh, "{out:?}");
        assert!(out.decomposed, "{} pieces", out.pieces.len());
        let total: f64 = out.pieces.iter().map(ConvexPiece::volume_m3).sum();
        assert!(
            total < 0.9 * out.hull_volume_m3,
            "{total} vs {}",
            out.hull_volume_m3
        );
        // Every mesh vertex lies in (or on) some piece.
        use parry3d_f64::query::PointQuery;
        let shapes = solids(&out);
        for v in &p {
            let d = shapes
                .iter()
                .map(|s| s.distance_to_local_point(v, true))
                .fold(f64::INFINITY, f64::min);
            assert!(d <= 1e-9, "vertex {v:?} is {d} m outside every piece");
        }
        // The notch of the L (outside the mesh, inside its hull) is free in the decomposition.
        let notch = Point3::new(0.1, 0.0, 0.12);
        let d = shapes
            .iter()
            .map(|s| s.distance_to_local_point(&notch, true))
            .fold(f64::INFINITY, f64::min);
        assert!(d > 0.02, "notch {d}");
    }

    /// Convex pieces as parry shapes, for the tests' own distance queries.
    fn solids(out: &Processed) -> Vec<parry3d_f64::shape::ConvexPolyhedron> {
        out.pieces
            .iter()
            .map(|c| {
                parry3d_f64::shape::ConvexPolyhedron::from_convex_mesh(
                    c.points.clone(),
                    &c.triangles,
                )
                .expect("convex")
            })
            .collect()
    }

    #[test]
    fn a_hull_reaching_far_past_a_compact_mesh_is_decomposed_by_its_reach() {
        // A slab with a block on one corner: the hull holds only ~1.3 × the mesh (under the
        // volume rule's 1.6) but its slanted faces stand tens of millimetres above the slab.
        let (mut p, mut t) = box_mesh(Vector3::zeros(), Vector3::new(0.15, 0.15, 0.05));
        let (p2, t2) = box_mesh(Vector3::new(0.1, 0.1, 0.1), Vector3::new(0.05, 0.05, 0.05));
        let base = p.len() as u32;
        p.extend(p2);
        t.extend(t2.into_iter().map(|f| f.map(|i| i + base)));
        let out = process("slab", &p, &t, [1.0; 3]).expect("slab");
        let mesh = out.mesh_volume_m3.expect("closed");
        assert!(out.hull_volume_m3 < OVER_COVER_MAX * mesh, "{out:?}");
        let surface = Surface::new(&p, &t).expect("surface");
        let (hp, ht) = parry3d_f64::transformation::convex_hull(&p);
        let hull_reach = over_cover_m(
            &[ConvexPiece {
                points: hp,
                triangles: ht,
            }],
            &surface,
            false,
        );
        assert!(
            hull_reach > 2.0 * OVER_COVER_MAX_M,
            "the hull reaches {hull_reach} m"
        );
        assert!(out.decomposed, "{} pieces", out.pieces.len());
        let reach = over_cover_m(&out.pieces, &surface, true);
        assert!(
            reach <= 0.8 * hull_reach,
            "{reach} vs the hull's {hull_reach}"
        );
        // Still a cover: every mesh vertex in (or on) a piece; and a point 30 mm above the
        // slab's far corner, inside the hull, is clear of every piece.
        use parry3d_f64::query::PointQuery;
        let shapes = solids(&out);
        let nearest = |x: &Point3<f64>| {
            shapes
                .iter()
                .map(|s| s.distance_to_local_point(x, true))
                .fold(f64::INFINITY, f64::min)
        };
        for v in &p {
            assert!(nearest(v) <= 1e-9, "vertex {v:?} is outside every piece");
        }
        let above = Point3::new(-0.12, -0.12, 0.08);
        assert!(nearest(&above) > 0.01, "{}", nearest(&above));
    }

    #[test]
    fn the_inside_test_counts_crossings_of_closed_surfaces() {
        let (p, t) = l_shape();
        let s = Surface::new(&p, &t).expect("surface");
        assert!(s.contains(&Point3::new(0.1, 0.0, 0.0)));
        assert!(s.contains(&Point3::new(-0.02, 0.0, 0.15)));
        assert!(!s.contains(&Point3::new(0.1, 0.0, 0.12)), "the notch");
        assert!(!s.contains(&Point3::new(0.5, 0.5, 0.5)));
        assert!((s.distance_m(&Point3::new(0.1, 0.0, 0.12)) - 0.1).abs() < 1e-9);
    }

    #[test]
    fn flat_and_empty_meshes_are_errors() {
        let p = vec![
            Point3::new(0.0, 0.0, 0.0),
            Point3::new(1.0, 0.0, 0.0),
            Point3::new(0.0, 1.0, 0.0),
        ];
        let e = process("flat.stl", &p, &[[0, 1, 2]], [1.0; 3]).expect_err("flat");
        assert!(e.to_string().contains("flat"), "{e}");
        let e = process("none.stl", &p, &[], [1.0; 3]).expect_err("empty");
        assert!(matches!(e, MeshError::Empty { .. }), "{e}");
    }

    #[test]
    fn package_uris_resolve_in_order_and_say_where_they_looked() {
        let dir = tempfile::tempdir().expect("tmp");
        let pkg = dir.path().join("pkgs").join("my_robot").join("meshes");
        std::fs::create_dir_all(&pkg).expect("mkdir");
        std::fs::write(pkg.join("a.stl"), b"x").expect("write");
        let r = Resolver {
            package_paths: vec![dir.path().join("pkgs")],
            ros_package_path: vec![],
        };
        let found = r
            .resolve("package://my_robot/meshes/a.stl", None)
            .expect("found");
        assert_eq!(found, pkg.join("a.stl"));
        // A package path that is the package itself.
        let r2 = Resolver {
            package_paths: vec![dir.path().join("pkgs").join("my_robot")],
            ros_package_path: vec![],
        };
        assert!(r2.resolve("package://my_robot/meshes/a.stl", None).is_ok());
        // From the URDF's directory's parents.
        let urdf_dir = dir.path().join("pkgs").join("my_robot").join("urdf");
        let none = Resolver::default();
        assert!(
            none.resolve("package://my_robot/meshes/a.stl", Some(&urdf_dir))
                .is_ok()
        );
        let e = none
            .resolve("package://other/meshes/a.stl", None)
            .expect_err("missing");
        assert!(e.contains("package `other` not found"), "{e}");
        let file = format!("file://{}", pkg.join("a.stl").display());
        assert!(none.resolve(&file, None).is_ok());
        assert!(none.resolve("meshes/a.stl", Some(&pkg.join(".."))).is_ok());
        assert!(none.resolve("nope.stl", Some(&pkg)).is_err());
    }
}
