//! CommonRoad XML (2018a, 2018b, 2020a) into the document model.
//!
//! Values may be `<exact>` or `<intervalStart>/<intervalEnd>` (the midpoint is taken). Times
//! are seconds in some files and integer time steps in others: when every time in the file is
//! an integer they are steps (the 2018b and 2020a schemas say so), otherwise seconds. Errors
//! name the element and its line.
//!
//! Every number is bounded as it is read (`Bound`): far beyond any recording, and tight enough
//! that no value can make the importer's memory or time grow past what the file's size gives,
//! so a corrupt value is refused here, before any geometry is built.

use std::collections::{BTreeMap, HashSet};

use roxmltree::Node;

use super::document::{
    Color, Directions, Document, Incoming, Intersection, Lanelet, Obstacle, Role, State, TrafficLight, Version,
    class_of,
};
use crate::scene::sample::{LaneLink, Point};

/// What is wrong and where: `line` is the element's line in the file (0: the file as a whole).
#[derive(Debug, thiserror::Error, PartialEq)]
#[error("{}{msg}", if *line > 0 { format!("line {line}: ") } else { String::new() })]
pub struct ParseError {
    pub line: u32,
    pub msg: String,
}

impl ParseError {
    fn whole(msg: impl Into<String>) -> Self {
        Self { line: 0, msg: msg.into() }
    }
}

/// The range a kind of value must lie in, `±max` (its unit, and what it is, for the message).
#[derive(Clone, Copy, Debug)]
pub struct Bound {
    pub max: f64,
    pub unit: &'static str,
    pub what: &'static str,
}

/// Point coordinates, m: scenarios are local maps, a few hundred metres across.
pub const COORDINATE: Bound = Bound { max: 1e5, unit: "m", what: "coordinates" };
/// Lengths, widths and radii of shapes, m.
pub const SIZE: Bound = Bound { max: 1e3, unit: "m", what: "shape sizes" };
/// Times, s or time steps (about 11 days at 0.1 s).
pub const TIME: Bound = Bound { max: 1e7, unit: "s or steps", what: "times" };
/// Velocities (m/s), accelerations (m/s²) and speed limits (m/s).
pub const RATE: Bound = Bound { max: 1e3, unit: "m/s or m/s²", what: "velocities and accelerations" };
/// Orientations, rad.
pub const ORIENTATION: Bound = Bound { max: 1e3, unit: "rad", what: "orientations" };
/// The shortest `timeStepSize` (or `--time-step`), s: 1 kHz, far above any recording's rate;
/// shorter, every state falls within one frame and no check can measure anything.
pub const MIN_TIME_STEP: f64 = 1e-3;
/// `timeStepSize`, s: resampling interpolates up to 1.5 steps, so this bounds the frames per state.
pub const MAX_TIME_STEP: f64 = 1.0;
/// The length of one lanelet bound, m: lanes are resampled at 1 m.
pub const MAX_BOUND_LENGTH: f64 = 1e4;
/// All lanelet bounds of a file together, m.
pub const MAX_TOTAL_BOUND_LENGTH: f64 = 1e6;

/// Traffic sign ids that carry a speed limit in their `additionalValue` (m/s): German 274,
/// US R2-1, and the 2020 generic name.
const SPEED_LIMIT_SIGNS: [&str; 3] = ["274", "R2-1", "MAX_SPEED"];
/// Times within this of an integer count as integers when telling steps from seconds.
const INTEGER_TIME_TOLERANCE: f64 = 1e-9;

/// `<tag id="..">`, the way every error names an element.
fn tag(n: Node) -> String {
    let attrs: String = ["id", "ref"].iter().filter_map(|a| n.attribute(*a).map(|v| format!(" {a}=\"{v}\""))).collect();
    format!("<{}{}>", n.tag_name().name(), attrs)
}

fn line_of(n: Node) -> u32 {
    n.document().text_pos_at(n.range().start).row
}

/// `line N: <tag id="..">`, an element named inside a message.
fn name(n: Node) -> String {
    format!("line {}: {}", line_of(n), tag(n))
}

fn fail<T>(n: Node, msg: impl std::fmt::Display) -> Result<T, ParseError> {
    Err(ParseError { line: line_of(n), msg: format!("{}: {msg}", tag(n)) })
}

fn children<'a, 'i>(n: Node<'a, 'i>, tag: &'a str) -> impl Iterator<Item = Node<'a, 'i>> + 'a {
    n.children().filter(move |c| c.is_element() && c.tag_name().name() == tag)
}

fn child<'a, 'i>(n: Node<'a, 'i>, tag: &'a str) -> Option<Node<'a, 'i>> {
    children(n, tag).next()
}

fn req<'a, 'i>(n: Node<'a, 'i>, tag: &'a str) -> Result<Node<'a, 'i>, ParseError> {
    child(n, tag).map_or_else(|| fail(n, format!("missing <{tag}>")), Ok)
}

fn number(n: Node, b: Bound) -> Result<f64, ParseError> {
    let t = n.text().unwrap_or("").trim();
    match t.parse::<f64>() {
        Ok(v) if v.abs() <= b.max => Ok(v),
        Ok(v) if v.is_finite() => {
            fail(n, format!("'{t}' is outside ±{} {}, the bound on {} (docs/COMMONROAD.md)", b.max, b.unit, b.what))
        }
        _ => fail(n, format!("'{t}' is not a finite number")),
    }
}

fn u64_attr(n: Node, attr: &str) -> Result<u64, ParseError> {
    let Some(v) = n.attribute(attr) else { return fail(n, format!("missing attribute {attr}")) };
    v.trim().parse().or_else(|_| fail(n, format!("{attr}=\"{v}\" is not a non-negative integer")))
}

/// An exact value or the midpoint of an interval.
fn value(n: Node, bound: Bound) -> Result<f64, ParseError> {
    if let Some(e) = child(n, "exact") {
        return number(e, bound);
    }
    match (child(n, "intervalStart"), child(n, "intervalEnd")) {
        (Some(a), Some(b)) => Ok(0.5 * (number(a, bound)? + number(b, bound)?)),
        _ => fail(n, "needs <exact> or <intervalStart> and <intervalEnd>"),
    }
}

fn opt_value(n: Node, tag: &str, bound: Bound) -> Result<Option<f64>, ParseError> {
    child(n, tag).map(|c| value(c, bound)).transpose()
}

fn point(n: Node) -> Result<Point, ParseError> {
    Ok([number(req(n, "x")?, COORDINATE)?, number(req(n, "y")?, COORDINATE)?])
}

fn points(n: Node, min: usize) -> Result<Vec<Point>, ParseError> {
    let pts = children(n, "point").map(point).collect::<Result<Vec<_>, _>>()?;
    if pts.len() < min {
        return fail(n, format!("needs at least {min} points, has {}", pts.len()));
    }
    Ok(pts)
}

/// The bounding rectangle of a `<shape>` in the obstacle's frame.
struct Footprint {
    length: f64,
    width: f64,
    /// Centre offset and heading offset in the obstacle frame.
    center: Point,
    orientation: f64,
}

fn footprint(shape: Node, warnings: &mut Vec<String>) -> Result<Footprint, ParseError> {
    let parts: Vec<Node> = shape.children().filter(|c| c.is_element()).collect();
    if let [r] = parts[..]
        && r.tag_name().name() == "rectangle"
    {
        let center = child(r, "center").map(point).transpose()?.unwrap_or([0.0, 0.0]);
        let orientation = child(r, "orientation").map(|o| number(o, ORIENTATION)).transpose()?.unwrap_or(0.0);
        let (length, width) = (number(req(r, "length")?, SIZE)?, number(req(r, "width")?, SIZE)?);
        if !(length > 0.0 && width > 0.0) {
            return fail(r, "length and width must be positive");
        }
        return Ok(Footprint { length, width, center, orientation });
    }
    // Anything else: the axis-aligned bounding rectangle of every part, in the obstacle frame.
    let mut pts: Vec<Point> = Vec::new();
    for p in &parts {
        match p.tag_name().name() {
            "rectangle" => {
                let (l, w) = (number(req(*p, "length")?, SIZE)? / 2.0, number(req(*p, "width")?, SIZE)? / 2.0);
                let c = child(*p, "center").map(point).transpose()?.unwrap_or([0.0, 0.0]);
                let o = child(*p, "orientation").map(|o| number(o, ORIENTATION)).transpose()?.unwrap_or(0.0);
                let (s, co) = o.sin_cos();
                for (a, b) in [(l, w), (l, -w), (-l, w), (-l, -w)] {
                    pts.push([c[0] + co * a - s * b, c[1] + s * a + co * b]);
                }
            }
            "circle" => {
                let r = number(req(*p, "radius")?, SIZE)?;
                let c = child(*p, "center").map(point).transpose()?.unwrap_or([0.0, 0.0]);
                pts.extend([[c[0] - r, c[1] - r], [c[0] + r, c[1] + r]]);
            }
            "polygon" => pts.extend(points(*p, 3)?),
            other => return fail(*p, format!("unknown shape <{other}>")),
        }
    }
    if pts.is_empty() {
        return fail(shape, "needs a <rectangle>, <circle> or <polygon>");
    }
    let lo = pts.iter().fold([f64::MAX; 2], |m, p| [m[0].min(p[0]), m[1].min(p[1])]);
    let hi = pts.iter().fold([f64::MIN; 2], |m, p| [m[0].max(p[0]), m[1].max(p[1])]);
    let kinds: Vec<&str> = parts.iter().map(|p| p.tag_name().name()).collect();
    warnings.push(format!("{}: {} replaced by its bounding rectangle", name(shape), kinds.join("+")));
    let (length, width) = (hi[0] - lo[0], hi[1] - lo[1]);
    if !(length > 0.0 && width > 0.0) {
        return fail(shape, "has a zero-area bounding rectangle");
    }
    if length.max(width) > SIZE.max {
        return fail(
            shape,
            format!(
                "its bounding rectangle is {length:.0} × {width:.0} m, beyond the bound of {} m on shape sizes",
                SIZE.max
            ),
        );
    }
    Ok(Footprint { length, width, center: [0.5 * (lo[0] + hi[0]), 0.5 * (lo[1] + hi[1])], orientation: 0.0 })
}

/// A state's position: a point, or the centre of an uncertain region.
fn position(n: Node) -> Result<Point, ParseError> {
    if let Some(p) = child(n, "point") {
        return point(p);
    }
    for tag in ["rectangle", "circle"] {
        if let Some(r) = child(n, tag) {
            return point(req(r, "center")?);
        }
    }
    if let Some(poly) = child(n, "polygon") {
        let pts = points(poly, 3)?;
        let k = pts.len() as f64;
        return Ok([pts.iter().map(|p| p[0]).sum::<f64>() / k, pts.iter().map(|p| p[1]).sum::<f64>() / k]);
    }
    fail(n, "needs a <point> (or a <rectangle>/<circle>/<polygon> region)")
}

/// A state with its raw time (seconds or steps, decided once the whole file is read).
fn state(n: Node, fp: &Footprint) -> Result<State, ParseError> {
    let p = position(req(n, "position")?)?;
    let heading = value(req(n, "orientation")?, ORIENTATION)?;
    let (s, c) = heading.sin_cos();
    let (cx, cy) = (fp.center[0], fp.center[1]);
    Ok(State {
        time: value(req(n, "time")?, TIME)?,
        x: p[0] + c * cx - s * cy,
        y: p[1] + s * cx + c * cy,
        heading: heading + fp.orientation,
        velocity: opt_value(n, "velocity", RATE)?,
        acceleration: opt_value(n, "acceleration", RATE)?,
    })
}

fn obstacle(n: Node, role: Role, warnings: &mut Vec<String>) -> Result<Obstacle, ParseError> {
    let id = u64_attr(n, "id")?;
    let kind = req(n, "type")?.text().unwrap_or("").trim().to_owned();
    let class = class_of(role, &kind).unwrap_or_else(|| {
        warnings.push(format!("{}: unknown type '{kind}', treated as a vehicle", name(n)));
        crate::scene::sample::AgentClass::Vehicle
    });
    let fp = footprint(req(n, "shape")?, warnings)?;
    let mut states = Vec::new();
    if let Some(s) = child(n, "initialState") {
        states.push(state(s, &fp)?);
    }
    if let Some(t) = child(n, "trajectory") {
        for s in children(t, "state") {
            states.push(state(s, &fp)?);
        }
    }
    if states.is_empty() {
        if role == Role::Dynamic {
            return fail(n, "a dynamic obstacle needs <initialState> or <trajectory> states");
        }
        // A 2018 static obstacle: its shape is placed in the world by the shape itself.
        let (x, y, heading) = (fp.center[0], fp.center[1], fp.orientation);
        states.push(State { time: 0.0, x, y, heading, velocity: Some(0.0), acceleration: Some(0.0) });
    }
    // A recording lists its states in time order, once each: anything else is a corrupt file,
    // which sorting would have hidden.
    for w in states.windows(2) {
        if w[1].time == w[0].time {
            return fail(n, format!("obstacle {id} has two states at time {}; each time once", w[0].time));
        }
        if w[1].time < w[0].time {
            return fail(
                n,
                format!(
                    "obstacle {id}: its state at time {} comes after time {}; states run in time order",
                    w[1].time, w[0].time
                ),
            );
        }
    }
    Ok(Obstacle { id, role, kind, class, length: fp.length, width: fp.width, states })
}

fn link(n: Node) -> Result<LaneLink, ParseError> {
    let same_direction = match n.attribute("drivingDir") {
        Some("same") => true,
        Some("opposite") => false,
        Some(o) => return fail(n, format!("drivingDir=\"{o}\" is neither 'same' nor 'opposite'")),
        None => return fail(n, "missing attribute drivingDir"),
    };
    Ok(LaneLink { id: u64_attr(n, "ref")?, same_direction })
}

fn polyline_length(p: &[Point]) -> f64 {
    p.windows(2).map(|w| (w[1][0] - w[0][0]).hypot(w[1][1] - w[0][1])).sum()
}

/// A lanelet bound's points, at most `MAX_BOUND_LENGTH` long.
fn bound(n: Node) -> Result<Vec<Point>, ParseError> {
    let pts = points(n, 2)?;
    let len = polyline_length(&pts);
    if len > MAX_BOUND_LENGTH {
        return fail(n, format!("is {len:.0} m long, beyond the bound of {MAX_BOUND_LENGTH} m on one lanelet bound"));
    }
    Ok(pts)
}

fn lanelet(n: Node, signs: &BTreeMap<u64, f64>) -> Result<Lanelet, ParseError> {
    let left = bound(req(n, "leftBound")?)?;
    let right = bound(req(n, "rightBound")?)?;
    let refs = |tag| children(n, tag).map(|c| u64_attr(c, "ref")).collect::<Result<Vec<_>, _>>();
    let speed_limit = match child(n, "speedLimit") {
        Some(s) if child(s, "exact").is_some() || child(s, "intervalStart").is_some() => Some(value(s, RATE)?),
        Some(s) => Some(number(s, RATE)?),
        None => children(n, "trafficSignRef")
            .find_map(|r| r.attribute("ref")?.parse().ok().and_then(|i| signs.get(&i)))
            .copied(),
    };
    Ok(Lanelet {
        id: u64_attr(n, "id")?,
        left,
        right,
        predecessors: refs("predecessor")?,
        successors: refs("successor")?,
        adjacent_left: child(n, "adjacentLeft").map(link).transpose()?,
        adjacent_right: child(n, "adjacentRight").map(link).transpose()?,
        speed_limit,
        in_intersection: false,
        traffic_lights: refs("trafficLightRef")?,
    })
}

fn color(n: Node) -> Result<Color, ParseError> {
    match n.text().map(str::trim) {
        Some("red") => Ok(Color::Red),
        Some("redYellow") => Ok(Color::RedYellow),
        Some("yellow") => Ok(Color::Yellow),
        Some("green") => Ok(Color::Green),
        Some("inactive") => Ok(Color::Inactive),
        other => fail(n, format!("'{}' is not a traffic light colour", other.unwrap_or(""))),
    }
}

fn integer(n: Node) -> Result<u64, ParseError> {
    let t = n.text().unwrap_or("").trim();
    match t.parse::<u64>() {
        Ok(v) if v as f64 <= TIME.max => Ok(v),
        Ok(_) => fail(n, format!("'{t}' is beyond {} time steps, the bound on {}", TIME.max, TIME.what)),
        Err(_) => fail(n, format!("'{t}' is not a non-negative integer")),
    }
}

fn traffic_light(n: Node) -> Result<TrafficLight, ParseError> {
    let mut cycle = Vec::new();
    let mut offset = 0;
    if let Some(c) = child(n, "cycle") {
        for e in children(c, "cycleElement") {
            cycle.push((color(req(e, "color")?)?, integer(req(e, "duration")?)?));
        }
        offset = child(c, "timeOffset").map(integer).transpose()?.unwrap_or(0);
    }
    let dir = child(n, "direction").and_then(|d| d.text()).map(str::trim).unwrap_or("all");
    let directions = match dir {
        "all" => Directions { left: true, straight: true, right: true },
        "left" => Directions { left: true, straight: false, right: false },
        "straight" => Directions { left: false, straight: true, right: false },
        "right" => Directions { left: false, straight: false, right: true },
        "leftStraight" => Directions { left: true, straight: true, right: false },
        "straightRight" => Directions { left: false, straight: true, right: true },
        "leftRight" => Directions { left: true, straight: false, right: true },
        other => return fail(n, format!("<direction> '{other}' is not a traffic light direction")),
    };
    let active = child(n, "active").and_then(|a| a.text()).is_none_or(|t| t.trim() != "false");
    Ok(TrafficLight { id: u64_attr(n, "id")?, cycle, offset, directions, active })
}

fn intersection(n: Node) -> Result<Intersection, ParseError> {
    let refs = |n: Node, tag| children(n, tag).map(|c| u64_attr(c, "ref")).collect::<Result<Vec<_>, _>>();
    let incomings = children(n, "incoming")
        .map(|i| {
            Ok(Incoming {
                lanelets: refs(i, "incomingLanelet")?,
                right: refs(i, "successorsRight")?,
                straight: refs(i, "successorsStraight")?,
                left: refs(i, "successorsLeft")?,
            })
        })
        .collect::<Result<Vec<_>, ParseError>>()?;
    Ok(Intersection { id: u64_attr(n, "id")?, incomings })
}

/// Every lanelet reference must name a lanelet of the file.
fn check_refs(root: Node, ids: &HashSet<u64>) -> Result<(), ParseError> {
    const LANELET_REFS: [&str; 8] = [
        "predecessor",
        "successor",
        "adjacentLeft",
        "adjacentRight",
        "incomingLanelet",
        "successorsRight",
        "successorsStraight",
        "successorsLeft",
    ];
    for n in root.descendants().filter(|n| n.is_element() && LANELET_REFS.contains(&n.tag_name().name())) {
        let r = u64_attr(n, "ref")?;
        if !ids.contains(&r) {
            let owner = n.ancestors().find(|a| a.has_tag_name("lanelet") || a.has_tag_name("intersection"));
            let inside = owner.map(|o| format!(" (in {})", name(o))).unwrap_or_default();
            return fail(n, format!("dangling reference: there is no lanelet {r}{inside}"));
        }
    }
    Ok(())
}

pub fn parse(text: &str) -> Result<Document, ParseError> {
    parse_with(text, None)
}

/// `parse`, with `time_step` (s) in place of the file's `timeStepSize` where given.
pub fn parse_with(text: &str, step_override: Option<f64>) -> Result<Document, ParseError> {
    let xml = roxmltree::Document::parse(text).map_err(|e| ParseError::whole(format!("malformed XML: {e}")))?;
    let root = xml.root_element();
    if root.tag_name().name() != "commonRoad" {
        return fail(root, "the root element must be <commonRoad>");
    }
    let Some(v) = root.attribute("commonRoadVersion") else { return fail(root, "missing attribute commonRoadVersion") };
    let Some(version) = Version::parse(v) else {
        return fail(root, format!("commonRoadVersion=\"{v}\" is not one of 2018a, 2018b, 2020a"));
    };
    let time_step = match root.attribute("timeStepSize").map(|t| t.trim().parse::<f64>()) {
        Some(Ok(t)) if (MIN_TIME_STEP..=MAX_TIME_STEP).contains(&t) => t,
        Some(_) => {
            return fail(root, format!("timeStepSize must be between {MIN_TIME_STEP} and {MAX_TIME_STEP} s"));
        }
        None => return fail(root, "missing attribute timeStepSize"),
    };
    let time_step = step_override.unwrap_or(time_step);
    let mut warnings = Vec::new();

    let mut signs = BTreeMap::new();
    for s in children(root, "trafficSign") {
        for e in children(s, "trafficSignElement") {
            let id = child(e, "trafficSignID").and_then(|i| i.text()).unwrap_or("").trim();
            if SPEED_LIMIT_SIGNS.contains(&id)
                && let Some(v) = child(e, "additionalValue")
            {
                signs.insert(u64_attr(s, "id")?, number(v, RATE)?);
            }
        }
    }
    let mut lanelets = Vec::new();
    let mut total = 0.0;
    for n in children(root, "lanelet") {
        let l = lanelet(n, &signs)?;
        total += polyline_length(&l.left) + polyline_length(&l.right);
        if total > MAX_TOTAL_BOUND_LENGTH {
            return fail(
                n,
                format!(
                    "the lanelet bounds so far are {total:.0} m long, beyond the bound of {MAX_TOTAL_BOUND_LENGTH} m on a file's"
                ),
            );
        }
        lanelets.push(l);
    }
    if lanelets.is_empty() {
        return fail(root, "has no <lanelet>");
    }
    let ids: HashSet<u64> = lanelets.iter().map(|l| l.id).collect();
    if ids.len() != lanelets.len() {
        return fail(root, "two lanelets share an id");
    }
    check_refs(root, &ids)?;
    let intersections = children(root, "intersection").map(intersection).collect::<Result<Vec<_>, _>>()?;
    let connectors: HashSet<u64> = intersections.iter().flat_map(|i| i.connectors()).collect();
    for l in &mut lanelets {
        l.in_intersection = connectors.contains(&l.id);
    }
    let traffic_lights = children(root, "trafficLight").map(traffic_light).collect::<Result<Vec<_>, _>>()?;
    let light_ids: HashSet<u64> = traffic_lights.iter().map(|t| t.id).collect();
    for n in root.descendants().filter(|n| n.has_tag_name("trafficLightRef")) {
        let r = u64_attr(n, "ref")?;
        if !light_ids.contains(&r) {
            return fail(n, format!("dangling reference: there is no traffic light {r}"));
        }
    }

    let mut obstacles = Vec::new();
    for n in root.children().filter(|c| c.is_element()) {
        let role = match n.tag_name().name() {
            "dynamicObstacle" => Role::Dynamic,
            "staticObstacle" => Role::Static,
            "obstacle" => match req(n, "role")?.text().map(str::trim) {
                Some("dynamic") => Role::Dynamic,
                Some("static") => Role::Static,
                other => return fail(n, format!("<role> '{}' is neither dynamic nor static", other.unwrap_or(""))),
            },
            _ => continue,
        };
        obstacles.push(obstacle(n, role, &mut warnings)?);
    }
    // Steps or seconds: integer times everywhere mean steps.
    let steps =
        obstacles.iter().flat_map(|o| &o.states).all(|s| (s.time - s.time.round()).abs() < INTEGER_TIME_TOLERANCE);
    if steps {
        for s in obstacles.iter_mut().flat_map(|o| o.states.iter_mut()) {
            s.time *= time_step;
        }
    } else if step_override.is_some() {
        return fail(
            root,
            "--time-step rescales times given in time steps, and this file's times are in seconds: it would change nothing (drop --time-step)",
        );
    }
    let benchmark_id = root.attribute("benchmarkID").unwrap_or("").to_owned();
    Ok(Document {
        benchmark_id,
        version,
        time_step,
        times_in_steps: steps,
        lanelets,
        obstacles,
        traffic_lights,
        intersections,
        warnings,
    })
}
