//! `wpg sim`: run a scenario offline, tick by tick, and write its CSV files and plots.

use std::fs::File;
use std::io::{BufWriter, Write};
use std::path::{Path, PathBuf};

use anyhow::{Context, Result};
use wpg_common::config::Scenario;
use wpg_common::msgs::{CartesianRef, CommandAck, FootPose, JointState, WalkState};
use wpg_common::robot::GaitGeometry;
use wpg_footstep::Landing;

use crate::feasibility::{self, Sole, ZmpRow};
use crate::offline::Pipeline;
use crate::plots::{self, PlotData};
use crate::record;
use crate::robot::{Ik, RobotBody};
use crate::script::ScriptPlayer;
use wpg_model::{ZmpSettings, whole_body_zmp};

/// Everything a scenario run produced, tick by tick.
pub struct ScenarioRun {
    pub references: Vec<CartesianRef>,
    pub landings: Vec<Landing>,
    pub acks: Vec<CommandAck>,
    /// IK output per tick, when the run included the whole-body IK.
    pub joints: Vec<JointState>,
    pub joint_names: Vec<String>,
    pub geometry: GaitGeometry,
    /// The ZMP of every tick against its support polygon (`zmp.csv`).
    pub feasibility: Vec<ZmpRow>,
}

impl ScenarioRun {
    /// The state of the last tick.
    pub fn final_state(&self) -> WalkState {
        self.references.last().map_or(WalkState::Idle, |r| r.sagittal.state)
    }
}

/// Run `scenario` in-process until it ends (Idle for `end.idle_s` after its last command, or
/// `end.max_s`). With `with_ik`, every tick's reference also goes through the whole-body IK.
pub fn simulate(scenario: &Scenario, with_ik: bool) -> Result<ScenarioRun> {
    simulate_with(scenario, with_ik, |_, _| Ok(()))
}

/// [`simulate`], calling `on_tick` after every tick with the pipeline (its messages of the
/// tick) and the tick's IK output.
pub fn simulate_with(
    scenario: &Scenario,
    with_ik: bool,
    mut on_tick: impl FnMut(&Pipeline, Option<&JointState>) -> Result<()>,
) -> Result<ScenarioRun> {
    let stack = &scenario.stack;
    let body = RobotBody::load(&stack.robot, &stack.robot_path)?;
    let geometry = body.gait_geometry()?;
    let robot = stack.robot.name.as_str();
    let mut pipeline = Pipeline::new(
        robot,
        stack.gait.clone(),
        &stack.lateral,
        geometry.clone(),
        stack.robot.multibody.clone(),
    )
    .with_context(|| format!("building the gait for {}", scenario.path.display()))?;
    let mut ik = if with_ik { Some(Ik::new(&body, &stack.robot, stack.gait.dt)?) } else { None };
    let mut player = ScriptPlayer::new(robot, &scenario.script);
    let mut run = ScenarioRun {
        references: Vec::new(),
        landings: Vec::new(),
        acks: Vec::new(),
        joints: Vec::new(),
        joint_names: body.joint_names(),
        geometry,
        feasibility: Vec::new(),
    };
    let mut commands = Vec::new();
    let mut idle_ticks = 0u64;
    for tick in 0..=scenario.max_ticks {
        commands.clear();
        let previous = run.references.last().map(|r| &r.sagittal);
        player.due(tick, previous, &mut commands);
        let reference = pipeline
            .tick(&commands)
            .with_context(|| format!("tick {tick} of {}", scenario.path.display()))?
            .clone();
        let events = pipeline.events();
        run.acks.extend(events.acks.iter().cloned());
        run.landings.extend(events.landing);
        if let Some(ik) = ik.as_mut() {
            run.joints.push(ik.solve(&body, &reference));
        }
        on_tick(&pipeline, ik.as_ref().and(run.joints.last()))?;
        let idle = reference.sagittal.state == WalkState::Idle;
        run.references.push(reference);
        idle_ticks = if player.finished() && idle { idle_ticks + 1 } else { 0 };
        if idle_ticks > scenario.end_idle_ticks {
            break;
        }
    }
    let whole_body = if run.joints.len() >= 3 {
        let settings =
            ZmpSettings { gravity: stack.lateral.gravity, ..ZmpSettings::new(stack.gait.dt) };
        let samples = whole_body_zmp(&body.model, body.model.centroidal(), &run.joints, &settings)?;
        Some(samples.iter().map(feasibility::GroundReaction::of).collect::<Vec<_>>())
    } else {
        None
    };
    let g = &run.geometry;
    let sole = Sole { length: g.sole_length, width: g.sole_width };
    run.feasibility =
        feasibility::assess_run(&run.references, whole_body.as_deref(), sole, stack.gait.dt);
    Ok(run)
}

/// What `wpg sim` wrote.
pub struct SimFiles {
    pub files: Vec<PathBuf>,
}

fn create(path: &Path) -> Result<BufWriter<File>> {
    Ok(BufWriter::new(File::create(path).with_context(|| format!("creating {}", path.display()))?))
}

/// Write `trajectory.csv`, `footsteps.csv`, `joints.csv` (with the IK) and the plots.
pub fn write_outputs(
    scenario: &Scenario,
    run: &ScenarioRun,
    dir: &Path,
    plots: bool,
) -> Result<SimFiles> {
    std::fs::create_dir_all(dir).with_context(|| format!("creating {}", dir.display()))?;
    let mut files = Vec::new();
    let path = dir.join("trajectory.csv");
    let mut w = create(&path)?;
    writeln!(w, "{}", record::TRAJECTORY_HEADER)?;
    for r in &run.references {
        record::write_trajectory_row(&mut w, r)?;
    }
    w.flush()?;
    files.push(path);

    let path = dir.join("footsteps.csv");
    let mut w = create(&path)?;
    writeln!(w, "{}", record::FOOTSTEPS_HEADER)?;
    for l in &run.landings {
        record::write_footstep_row(&mut w, l, scenario.stack.gait.dt)?;
    }
    w.flush()?;
    files.push(path);

    let path = dir.join("zmp.csv");
    let mut w = create(&path)?;
    writeln!(w, "{}", feasibility::ZMP_HEADER)?;
    for (r, row) in run.references.iter().zip(&run.feasibility) {
        feasibility::write_zmp_row(&mut w, r, row)?;
    }
    w.flush()?;
    files.push(path);

    if !run.joints.is_empty() {
        let path = dir.join("joints.csv");
        let mut w = create(&path)?;
        writeln!(w, "{}", record::joints_header(&run.joint_names))?;
        for j in &run.joints {
            record::write_joints_row(&mut w, j)?;
        }
        w.flush()?;
        files.push(path);
    }

    if plots {
        let title = scenario.path.file_stem().and_then(|s| s.to_str()).unwrap_or("scenario");
        let g = &run.geometry;
        let data = PlotData {
            title,
            references: &run.references,
            landings: &run.landings,
            initial: [g.home_lsole, g.home_rsole] as [FootPose; 2],
            sole_length: g.sole_length,
            sole_width: g.sole_width,
            feasibility: &run.feasibility,
        };
        files.extend(plots::write_all(dir, &data)?);
    }
    Ok(SimFiles { files })
}
