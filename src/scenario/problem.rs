//! A scenario group's planning problem for the IS-MCTS planner: the group's map generated, its
//! goal resolved, its aircraft. The planner (`plugins/mcts`) knows nothing of scenarios; this
//! file builds its [`ScenarioProblem`] from one.

use super::{Scenario, ScenarioError, resolve_goal};
use crate::plugins::mcts::ScenarioProblem;
use crate::terrain::{MapGrid, generate};

impl ScenarioProblem {
    /// Generates group `group`'s map and resolves its goal (the error names the goal field).
    pub fn new(s: &Scenario, group: usize) -> Result<Self, ScenarioError> {
        let g = &s.groups[group];
        let mi = s.map_index(g).unwrap_or(0);
        let m = &s.maps[mi];
        let grid = MapGrid::new(&m.name, m.seed, &m.terrain, generate(&m.terrain, m.seed));
        let (spec, field) = match &g.goal {
            Some(goal) => (goal.clone(), format!("groups[{group}].goal")),
            None => (s.goal.clone(), "goal".to_string()),
        };
        let goal = resolve_goal(&grid, &spec).map_err(|msg| s.invalid(&field, msg))?;
        Ok(ScenarioProblem {
            grid,
            goal,
            params: g.aircraft.params(),
            tile_m: m.terrain.tile_m,
            z_max: s.limits.z_max_m,
            dt: s.limits.dt_s,
        })
    }
}
