//! Prints the trajectory of one aircraft of a scenario, one line per step:
//! `cargo run --release --example trace -- scenarios/default.ron GROUP INDEX`. Path guidance
//! adds (mode, final, spare height, distance to go, offset left of the centreline, heading
//! off the course in degrees, the strip's usable length, the aim point beyond the threshold).
use deadstick::aircraft::AircraftId;
use deadstick::app::{RunOptions, build_app};
use deadstick::prelude::*;
use deadstick::scenario::Scenario;
use deadstick::sim::SimStatus;

fn main() {
    let args: Vec<String> = std::env::args().collect();
    let s = Scenario::load(&args[1]).expect("scenario");
    let group: u16 = args.get(2).and_then(|a| a.parse().ok()).unwrap_or(0);
    let index: u32 = args.get(3).and_then(|a| a.parse().ok()).unwrap_or(0);
    let mut app = build_app(
        &s,
        &RunOptions {
            threads: 1,
            steps_per_update: 1,
            ..Default::default()
        },
    )
    .expect("app");
    {
        let w = app.world_mut();
        let mut q = w.query::<(&AircraftId, &deadstick::plugins::scripted::ScriptedGlide)>();
        for (id, c) in q.iter(w) {
            if id.group == group && id.index == index {
                println!("plan {:?}", c.plan);
            }
        }
    }
    loop {
        app.update();
        let w = app.world_mut();
        let mut q = w.query::<(
            &AircraftId,
            deadstick::aircraft::KinematicsQuery,
            Option<&OutcomeRecord>,
            Option<&deadstick::plugins::scripted::ScriptedGlide>,
        )>();
        let step = w.resource::<SimClock>().step;
        for (id, k, rec, sg) in q.iter(w) {
            let st = deadstick::aircraft::glider_state(k);
            if id.group == group && id.index == index {
                println!(
                    "{} {:.0} {:.0} {:.0} {:.0} {:.1} {:?} {:?} {:?}",
                    step,
                    st.pos.x,
                    st.pos.y,
                    st.pos.z,
                    st.heading().to_degrees(),
                    st.bank.to_degrees(),
                    st.phase,
                    rec.map(|r| r.outcome),
                    sg.and_then(|g| g.path).map(|g| {
                        let rel = st.pos.truncate() - g.threshold;
                        let n = g.course.perp();
                        (
                            g.mode,
                            g.final_m.round(),
                            g.spare_m.round(),
                            (-rel.dot(g.course)).round(),
                            rel.dot(n).round(),
                            (st.heading() - g.course.to_angle()).to_degrees().round(),
                            g.length_m.round(),
                            g.aim_m.round(),
                        )
                    })
                );
            }
        }
        if w.resource::<SimStatus>().active == 0 {
            break;
        }
    }
}
