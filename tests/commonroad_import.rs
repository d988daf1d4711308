//! CommonRoad import on the hand-written fixtures (tests/fixtures/commonroad, one per format
//! version; their header comments give the layouts the expectations below come from), the
//! parser's error messages, and the `import` command end to end.

use std::path::{Path, PathBuf};

use feasibleflow::geometry::Region;
use feasibleflow::geometry::region::signed_area;
use feasibleflow::scene::commonroad::{self, Options, lanes::LaneMap, parse};
use feasibleflow::scene::sample::{
    AGENT_FRAMES, AgentClass, DrivingCommand, Sample, SignalState, T0, ego, frame_of_step,
};

/// The importer rounds ego-frame values to 1e-5 (half of that either way), plus float noise.
const POS_TOL: f64 = 0.6e-5;
/// Areas of welded, cropped polygons (the boolean engine's integer grid), m².
const AREA_TOL: f64 = 1e-3;

fn fixture(name: &str) -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("tests/fixtures/commonroad").join(name)
}

fn import(name: &str) -> (Vec<Sample>, commonroad::FileImport) {
    let mut out = Vec::new();
    let r = commonroad::import_file(&fixture(name), &Options::default(), |s| {
        s.validate().map(|_| out.push(s)).map_err(|e| e.to_string())
    })
    .unwrap();
    (out, r)
}

fn close(a: f64, b: f64) -> bool {
    (a - b).abs() < POS_TOL
}

fn area(s: &Sample) -> f64 {
    s.map.drivable.iter().map(|p| signed_area(&p.exterior) + p.holes.iter().map(|h| signed_area(h)).sum::<f64>()).sum()
}

#[test]
fn v2018a_seconds_intervals_shapes_classes_and_map() {
    let (samples, r) = import("minimal_2018a.xml");
    let s = &r.summary;
    assert_eq!((s.samples, s.egos, s.no_route), (4, 2, 0));
    assert_eq!(s.skipped.get("not a vehicle"), Some(&3));
    assert_eq!(s.skipped.get("recorded for less than history + 4 s"), Some(&1));
    assert!(r.warnings.iter().any(|w| w.contains("<shape>") && w.contains("circle")), "{:?}", r.warnings);
    let tokens: Vec<&str> = samples.iter().map(|s| s.token.as_str()).collect();
    assert_eq!(
        tokens,
        ["fixture-2018a/v10/t1.0", "fixture-2018a/v11/t1.0", "fixture-2018a/v10/t2.0", "fixture-2018a/v11/t2.0"]
    );

    let car = &samples[0];
    // Ego: rear axle 1.461 m behind the recorded centre; 10 m/s along +x, recorded a = 0.25.
    assert_eq!(car.ego[T0].pose, feasibleflow::scene::Pose::new(0.0, 0.0, 0.0));
    assert!(close(car.ego[T0 + 10].pose.x, 10.0) && close(car.expert_plan()[7].x, 40.0));
    assert!(close(car.ego[T0].speed, 10.0) && close(car.ego[T0].acceleration, 0.25));
    // t = 3.0 s has orientation in [-0.1, 0.1] and velocity in [9, 11]: the midpoints.
    assert!(close(car.ego[T0 + 20].pose.heading, 0.0) && close(car.ego[T0 + 20].speed, 10.0));
    // History before the recording (t < 0) carries the first state backwards.
    assert!(close(car.ego[T0 - 10].pose.x, -10.0) && close(car.ego[T0 - 10].acceleration, 0.25));
    assert!(close(car.ego[0].pose.x, -20.0) && close(car.ego[0].speed, 10.0) && car.ego[0].acceleration == 0.0);

    let rear = 20.0 - ego::CENTER_OFFSET;
    let agent = |id| car.agents.iter().find(|a| a.id == id).unwrap_or_else(|| panic!("agent {id}"));
    let truck = agent(11);
    assert_eq!((truck.class, truck.length, truck.width), (AgentClass::Vehicle, 8.0, 2.5));
    let t = truck.at(T0).unwrap();
    assert!(close(t.pose.x, 38.0 - rear) && close(t.pose.y, 3.5), "{t:?}");
    assert!(close(t.vx, 8.0) && close(t.vy, 0.0), "speed by finite differences: {t:?}");
    let parked = agent(20);
    assert_eq!((parked.class, parked.length, parked.width), (AgentClass::StaticObject, 4.0, 2.0));
    assert!(
        parked.states.iter().all(|s| s.present
            && close(s.pose.x, 110.0 - rear)
            && close(s.pose.y, -3.75)
            && close(s.pose.heading, 0.1))
    );
    let ped = agent(12);
    assert_eq!(ped.class, AgentClass::Pedestrian);
    let present: Vec<usize> = (0..ped.states.len()).filter(|&i| ped.states[i].present).collect();
    assert_eq!(present, [T0 - 10, T0 - 9]);
    let bike = agent(14);
    assert_eq!((bike.class, bike.length, bike.width), (AgentClass::Cyclist, 0.8, 0.8));

    let lane = |id| car.map.lanes.iter().find(|l| l.id == id).unwrap();
    assert_eq!((lane(1).speed_limit, lane(2).speed_limit, lane(3).speed_limit), (20.0, 20.0, 15.0));
    assert_eq!((lane(1).successors.as_slice(), lane(2).predecessors.as_slice()), (&[2][..], &[1][..]));
    let l1 = lane(1).left_neighbor.unwrap();
    assert!(l1.id == 3 && l1.same_direction && lane(3).right_neighbor.unwrap().id == 1);
    assert!(lane(1).centerline.iter().all(|p| close(p[1], 0.0)) && close(lane(1).centerline[0][0], -rear));
    assert_eq!(lane(1).centerline.len(), 101);
    assert_eq!(lane(2).left_boundary.len(), 3);
    assert_eq!((car.map.route.as_slice(), car.command), (&[1, 2][..], DrivingCommand::Straight));
    // Lanes 1 and 3 meet 1e-6 m apart: one polygon, the seam inside, cut at x = 120.
    assert_eq!(car.map.drivable.len(), 1, "{:?}", car.map.drivable);
    assert!(car.map.drivable[0].holes.is_empty());
    let region = Region::new(&car.map.drivable);
    assert!(region.contains([50.0, 1.75]) && region.contains([50.0, 3.5]) && !region.contains([50.0, -2.0]));
    assert!(!region.contains([125.0, 0.0]));
    let expect = (120.0 + rear) * 3.5 + 100.0 * 3.5;
    assert!((area(car) - expect).abs() < AREA_TOL, "area {} vs {expect}", area(car));

    let truck_ego = &samples[1];
    assert!(close(truck_ego.ego[T0].speed, 8.0));
    assert_eq!(truck_ego.map.route, [3]);
}

#[test]
fn v2018b_steps_resampled_from_5_hz_and_a_left_turn() {
    let (samples, r) = import("minimal_2018b.xml");
    assert_eq!((r.summary.samples, r.summary.egos), (4, 1));
    assert!(r.warnings.iter().any(|w| w.contains("polygon")), "{:?}", r.warnings);
    // timeStepSize 0.2: t = 1.1 s lies halfway between steps 5 and 6 (x = 24 and 25).
    let first = &samples[0];
    assert_eq!(first.token, "fixture-2018b/v30/t1.0");
    assert!(close(first.ego[T0 + 1].pose.x, 0.5) && close(first.ego[T0 + 1].speed, 5.0));
    assert!(close(first.ego[frame_of_step(8)].pose.x, 20.0));
    let commands: Vec<DrivingCommand> = samples.iter().map(|s| s.command).collect();
    use DrivingCommand::*;
    assert_eq!(commands, [Straight, Straight, Left, Left]);
    // Driven [1] then [1, 2]; the 50 m extension runs through the short turn into lanelet 3.
    assert!(samples.iter().all(|s| s.map.route == [1, 2, 3]));
    let zone = samples[0].agents.iter().find(|a| a.id == 40).unwrap();
    assert_eq!((zone.class, zone.length, zone.width), (AgentClass::StaticObject, 4.0, 2.0));
    let z = zone.at(T0).unwrap();
    assert!(close(z.pose.x, 12.0 - (24.0 - ego::CENTER_OFFSET)) && close(z.pose.y, -2.0 - 1.75));
    // The turn's outer and inner bounds weld to the straight lanes: one region, no holes.
    assert!(samples.iter().all(|s| s.map.drivable.len() == 1 && s.map.drivable[0].holes.is_empty()));
}

#[test]
fn v2020a_initial_states_signs_intersections_and_opposite_lanes() {
    let (samples, r) = import("minimal_2020a.xml");
    let s = &r.summary;
    assert_eq!((s.samples, s.egos), (4, 2));
    assert_eq!(s.skipped.get("not a vehicle"), Some(&2));
    assert_eq!(s.skipped.get("recorded for less than history + 4 s"), Some(&1));
    let car = samples.iter().find(|s| s.token == "fixture-2020a/v200/t1.0").unwrap();
    // The initial state (t = 0, velocity interval 11..13) is frame T0 - 10.
    assert!(close(car.ego[T0 - 10].speed, 12.0) && close(car.ego[T0 - 10].pose.x, -12.0));
    let rear = 17.0 - ego::CENTER_OFFSET;
    let lane = |id| car.map.lanes.iter().find(|l| l.id == id).unwrap();
    assert_eq!((lane(100).speed_limit, lane(101).speed_limit, lane(102).speed_limit), (17.88, 11.18, 17.88));
    assert!(lane(102).in_intersection && !lane(100).in_intersection);
    let n = lane(100).left_neighbor.unwrap();
    assert!(n.id == 101 && !n.same_direction);
    assert_eq!((car.map.route.as_slice(), car.command), (&[100, 102][..], DrivingCommand::Straight));
    let parked = car.agents.iter().find(|a| a.id == 300).unwrap();
    let p = parked.at(0).unwrap();
    assert!(parked.class == AgentClass::StaticObject && close(p.pose.x, 91.0 - rear) && close(p.pose.y, 6.75));
    let oncoming = car.agents.iter().find(|a| a.id == 201).unwrap().at(T0).unwrap();
    assert!(close(oncoming.pose.x, 100.0 - rear) && close(oncoming.pose.heading.cos(), -1.0));
    assert!(close(oncoming.vx, -10.0) && close(oncoming.vy, 0.0));
    assert!((area(car) - (140.0 * 3.5 + 120.0 * 3.5)).abs() < AREA_TOL, "area {}", area(car));

    // Traffic light 950 governs connector 102: scenario step k shows the colour at
    // (k - 5) mod 100 of green 30, yellow 10, red 60; frame n of the sample is step 10 - 20 + n.
    let colour = |step: i64| match (step - 5).rem_euclid(100) {
        u if u < 30 => SignalState::Green,
        u if u < 40 => SignalState::Yellow,
        _ => SignalState::Red,
    };
    let signal = car.signal(102).expect("connector 102 has a light");
    assert_eq!(signal.states.len(), AGENT_FRAMES);
    assert!((0..AGENT_FRAMES).all(|n| signal.at(n) == colour(n as i64 - 10)));
    assert_eq!(
        (signal.at(T0), signal.at(T0 + 30), signal.at(T0 + 40)),
        (SignalState::Green, SignalState::Yellow, SignalState::Red)
    );
    assert_eq!(car.signals.len(), 1, "only connectors carry signals");
    // The intersection's area is its connector, 120..140 × 0..3.5 in the world.
    let inter = Region::new(&car.map.intersections);
    let inside = |x: f64, y: f64| inter.contains([x - rear, y - 1.75]);
    assert!(car.map.intersections.len() == 1 && inside(130.0, 1.75) && !inside(110.0, 1.75));
    assert!((signed_area(&car.map.intersections[0].exterior) - 20.0 * 3.5).abs() < AREA_TOL);
    // Agents carry 5 s of future, absent past the recording; the source is the log and time.
    assert!(car.agents.iter().all(|a| a.states.len() == AGENT_FRAMES));
    let src = car.source.as_ref().unwrap();
    assert_eq!((src.log.as_str(), src.time), ("fixture-2020a/v200", 1.0));
    // Driving straight at 12 m/s: no lateral motion.
    assert!(car.ego.iter().all(|e| e.lateral_velocity.abs() < POS_TOL && e.lateral_acceleration.abs() < POS_TOL));

    let west = samples.iter().find(|s| s.token == "fixture-2020a/v201/t1.0").unwrap();
    assert_eq!(west.map.route, [101]);
    let other = west.agents.iter().find(|a| a.id == 200).unwrap().at(T0).unwrap();
    assert!(close(other.pose.x, 100.0 + ego::CENTER_OFFSET - 17.0) && close(other.pose.y, 3.5), "{other:?}");
    assert!(close(other.vx, -12.0) && close(other.vy, 0.0));
}

#[test]
fn history_and_stride_options_change_the_start_times() {
    let text = std::fs::read_to_string(fixture("minimal_2018a.xml")).unwrap();
    let doc = parse(&text).unwrap();
    let map = LaneMap::new(&doc);
    let tokens = |history, stride| {
        let mut t = Vec::new();
        let opts = Options { history, stride, ..Options::default() };
        commonroad::extract::extract(&doc, &map, &opts, |s| Ok::<_, ()>(t.push(s.token))).unwrap();
        t
    };
    assert_eq!(tokens(2.0, 1.0), ["fixture-2018a/v10/t2.0", "fixture-2018a/v11/t2.0"]);
    assert_eq!(tokens(0.0, 2.0).len(), 4, "{:?}", tokens(0.0, 2.0));
    assert_eq!(tokens(1.0, 0.5).len(), 6);
}

const HEAD: &str = r#"<commonRoad commonRoadVersion="2018a" benchmarkID="e" timeStepSize="0.1">"#;
const LANE: &str = r#"<lanelet id="1"><leftBound><point><x>0</x><y>1</y></point><point><x>9</x><y>1</y></point></leftBound>
<rightBound><point><x>0</x><y>0</y></point><point><x>9</x><y>0</y></point></rightBound></lanelet>"#;

fn err(xml: &str) -> String {
    parse(xml).expect_err("must fail").to_string()
}

#[test]
fn malformed_and_incomplete_files_name_the_element() {
    assert!(err(&format!("{HEAD}{LANE}")).starts_with("malformed XML"), "truncated");
    let e = err(&format!("{HEAD}<lanelet id=\"7\"><rightBound/></lanelet></commonRoad>"));
    assert!(e.contains("<lanelet id=\"7\">") && e.contains("missing <leftBound>"), "{e}");
    let e = err(&format!("{HEAD}{}</commonRoad>", LANE.replace("<x>9</x><y>1</y>", "<x>nine</x><y>1</y>")));
    assert!(e.contains("<x>") && e.contains("'nine' is not a finite number") && e.starts_with("line 1"), "{e}");
    let e = err(&format!("{HEAD}{}</commonRoad>", LANE.replace("</lanelet>", "<successor ref=\"99\"/></lanelet>")));
    assert!(
        e.contains("<successor ref=\"99\">") && e.contains("no lanelet 99") && e.contains("<lanelet id=\"1\">"),
        "{e}"
    );
    let e = err(&format!(
        "{HEAD}{}</commonRoad>",
        LANE.replace("</lanelet>", "<adjacentLeft ref=\"5\" drivingDir=\"same\"/></lanelet>")
    ));
    assert!(e.contains("<adjacentLeft ref=\"5\">") && e.contains("no lanelet 5"), "{e}");
    let e =
        err(&format!("{HEAD}{}</commonRoad>", LANE.replace("</lanelet>", "<trafficLightRef ref=\"8\"/></lanelet>")));
    assert!(e.contains("<trafficLightRef ref=\"8\">") && e.contains("no traffic light 8"), "{e}");
    let light = r#"<trafficLight id="8"><cycle><cycleElement><duration>5</duration><color>blue</color></cycleElement></cycle></trafficLight>"#;
    let e = err(&format!("{HEAD}{LANE}{light}</commonRoad>"));
    assert!(e.contains("<color>") && e.contains("'blue' is not a traffic light colour"), "{e}");
    let ob = r#"<obstacle id="3"><role>dynamic</role><type>car</type><shape><rectangle><length>4</length><width>2</width></rectangle></shape>
<trajectory><state><position><point><x>1</x><y>0</y></point></position><orientation><exact>0</exact></orientation><time><exact>0</exact></time></state></trajectory></obstacle>"#;
    parse(&format!("{HEAD}{LANE}{ob}</commonRoad>")).expect("the obstacle itself is complete");
    let e = err(&format!("{HEAD}{LANE}{}</commonRoad>", ob.replace("<orientation><exact>0</exact></orientation>", "")));
    assert!(e.contains("<state>") && e.contains("missing <orientation>"), "{e}");
    let e = err(&format!("{HEAD}{LANE}{}</commonRoad>", ob.replace("<length>4</length>", "")));
    assert!(e.contains("<rectangle>") && e.contains("missing <length>"), "{e}");
    let e = err(&format!("{HEAD}{LANE}{}</commonRoad>", ob.replace("<width>2</width>", "<width>0</width>")));
    assert!(e.contains("<rectangle>") && e.contains("must be positive"), "{e}");
    let e = err(&format!("{HEAD}{LANE}{}</commonRoad>", ob.replace("dynamic", "flying")));
    assert!(e.contains("<obstacle id=\"3\">") && e.contains("'flying'"), "{e}");
    let e = err(&format!("{HEAD}{LANE}{}</commonRoad>", ob.replace("<exact>0</exact></time>", "</time>")));
    assert!(e.contains("<time>") && e.contains("<exact>"), "{e}");
    let e = err(&format!("{}{LANE}</commonRoad>", HEAD.replace("2018a", "2017")));
    assert!(e.contains("<commonRoad") && e.contains("2017"), "{e}");
    let e = err(&format!("{}{LANE}</commonRoad>", HEAD.replace(r#" timeStepSize="0.1""#, "")));
    assert!(e.contains("missing attribute timeStepSize"), "{e}");
    let e = err(&format!("{HEAD}</commonRoad>"));
    assert!(e.contains("has no <lanelet>"), "{e}");
}

#[test]
fn import_command_writes_a_set_and_leaves_nothing_on_bad_input() {
    let dir = std::env::temp_dir().join(format!("ff-cr-import-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    let out = dir.join("set.mcap");
    let bin = env!("CARGO_BIN_EXE_feasibleflow");
    // A folder is searched recursively (the fixtures' own folder also holds bad/).
    let folder = dir.join("in");
    std::fs::create_dir_all(folder.join("sub")).unwrap();
    for (f, to) in
        [("minimal_2018a.xml", "a.xml"), ("minimal_2018b.xml", "sub/b.xml"), ("minimal_2020a.xml", "sub/c.xml")]
    {
        std::fs::copy(fixture(f), folder.join(to)).unwrap();
    }
    let run = |args: &[&str]| std::process::Command::new(bin).args(args).output().unwrap();
    let o = run(&["import", "commonroad", folder.to_str().unwrap(), "--out", out.to_str().unwrap()]);
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    // The summary is progress, on stderr like every command's; stdout stays empty.
    let summary = String::from_utf8_lossy(&o.stderr);
    assert!(o.stdout.is_empty(), "{}", String::from_utf8_lossy(&o.stdout));
    assert!(summary.contains("a: 4 samples from 2 vehicles"), "{summary}");
    assert!(summary.contains("c: 4 samples from 2 vehicles"), "{summary}");
    let checks = "checks: speed ok (ratio 1.000, spread 0.000), heading ok (0.0% beyond 45°, median 0.0°), drivable ok (0.00% off)";
    assert!(summary.lines().find(|l| l.starts_with("c: ")).unwrap().contains(checks), "{summary}");
    assert!(summary.contains("wrote 12 samples from 3 files"), "{summary}");
    let set = feasibleflow::scene::io::read_all(&out).unwrap();
    assert_eq!(set.len(), 12);

    let bad = dir.join("bad.xml");
    std::fs::write(
        &bad,
        format!("{HEAD}{}</commonRoad>", LANE.replace("</lanelet>", "<successor ref=\"42\"/></lanelet>")),
    )
    .unwrap();
    let out2 = dir.join("bad.mcap");
    let o = run(&["import", "commonroad", bad.to_str().unwrap(), "--out", out2.to_str().unwrap()]);
    let stderr = String::from_utf8_lossy(&o.stderr);
    assert!(!o.status.success());
    assert!(stderr.contains("bad.xml") && stderr.contains("no lanelet 42") && stderr.lines().count() == 1, "{stderr}");
    assert!(!out2.exists() && !dir.join("bad.mcap.tmp").exists());
    std::fs::remove_dir_all(&dir).unwrap();
}

/// `import commonroad FILE --out OUT` with `extra` options.
fn import_cli(file: &Path, out: &Path, extra: &[&str]) -> std::process::Output {
    std::process::Command::new(env!("CARGO_BIN_EXE_feasibleflow"))
        .args(["import", "commonroad", file.to_str().unwrap(), "--out", out.to_str().unwrap()])
        .args(extra)
        .output()
        .unwrap()
}

/// The one `error:` line of a refused import (exit 1, nothing written; the summary lines of
/// files already read may come before it).
fn refusal(o: &std::process::Output, out: &Path) -> String {
    let err = String::from_utf8_lossy(&o.stderr).into_owned();
    assert_eq!(o.status.code(), Some(1), "{err}");
    let errors: Vec<&str> = err.lines().filter(|l| l.starts_with("error: ")).collect();
    assert!(errors.len() == 1 && err.lines().last() == Some(errors[0]), "{err}");
    assert!(!out.exists());
    errors[0].to_owned()
}

#[test]
fn a_file_that_contradicts_itself_is_refused_saying_what_would_make_it_agree() {
    let dir = std::env::temp_dir().join(format!("ff-cr-checks-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&dir);
    std::fs::create_dir_all(&dir).unwrap();
    let out = dir.join("set.mcap");
    // timeStepSize 0.05 where the positions advance at 0.1 s: speeds twice the recorded ones.
    let half = fixture("bad/half_time_step.xml");
    let e = refusal(&import_cli(&half, &out, &[]), &out);
    assert!(
        e.contains("half_time_step.xml: speed check: positions advance 2.00× as far per time step as the recorded velocities say (median of 139 moving pairs, spread 0.00); a time step of 0.1 s would make them agree (--time-step 0.1); --lenient imports it anyway"),
        "{e}"
    );
    // With the time step that makes them agree: accepted, and exactly the consistent file's samples.
    let o = import_cli(&half, &out, &["--time-step", "0.1"]);
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    let (expect, _) = import("minimal_2020a.xml");
    assert_eq!(feasibleflow::scene::io::read_all(&out).unwrap(), expect);
    std::fs::remove_file(&out).unwrap();
    let e = refusal(&import_cli(&fixture("bad/heading_from_north.xml"), &out, &[]), &out);
    assert!(e.contains("heading check: the orientation differs from the direction of motion by more than 45° in 100% of 139 moving pairs (median 90°)"), "{e}");
    let off = fixture("bad/off_map.xml");
    let e = refusal(&import_cli(&off, &out, &[]), &out);
    assert!(
        e.contains(
            "drivable check: 100.0% of the expert poses (32 of 32) have a footprint corner off the drivable region"
        ),
        "{e}"
    );
    // --lenient imports it, the summary says which check failed, and every sample is marked.
    let o = import_cli(&off, &out, &["--lenient"]);
    let summary = String::from_utf8_lossy(&o.stderr);
    assert!(
        o.status.success()
            && summary.contains("heading ok (0.0% beyond 45°, median 0.0°), drivable FAILED (100.00% off)"),
        "{summary}"
    );
    let set = feasibleflow::scene::io::read_all(&out).unwrap();
    assert!(set.len() == 4 && set.iter().all(|s| s.source.as_ref().unwrap().failed_checks == ["drivable"]));
    let e = refusal(&import_cli(&fixture("bad/no_vehicle.xml"), &dir.join("none.mcap"), &[]), &dir.join("none.mcap"));
    assert!(e.contains("no samples: no vehicle of the 1 file is recorded"), "{e}");
    let e = refusal(&import_cli(&half, &dir.join("t.mcap"), &["--time-step", "2"]), &dir.join("t.mcap"));
    assert!(e.contains("--time-step must be between 0.001 and 1 s"), "{e}");
    std::fs::remove_dir_all(&dir).unwrap();
}
