//! `playfusion kinematics`: the arm's link poses from its joint positions, by the same forward
//! kinematics the workspace guard uses (control/kinematics.rs), for checking a URDF or a pose.

use crate::control::kinematics::{urdf_text, Chain};
use std::path::PathBuf;

#[derive(clap::Args)]
pub struct Args {
    /// A URDF file, or a bundled chain: `panda` (the Panda's and FR3's) or `kitchen_panda` (the
    /// Franka Kitchen simulation's).
    #[arg(long, default_value = "panda")]
    urdf: String,
    /// The link the chain ends at.
    #[arg(long, default_value = "panda_hand_tcp")]
    tip: String,
    /// Joint positions of the chain's movable joints, base to tip, rad (comma-separated).
    #[arg(long, value_delimiter = ',', allow_hyphen_values = true, conflicts_with = "configurations")]
    joints: Option<Vec<f64>>,
    /// A JSON file with a list of joint-position lists: every configuration's poses, as JSON.
    #[arg(long)]
    configurations: Option<PathBuf>,
}

pub fn run(a: Args) -> anyhow::Result<()> {
    let xml = urdf_text(&a.urdf).map_err(anyhow::Error::msg)?;
    let chain = Chain::from_urdf(&xml, &a.tip)?;
    let configurations: Vec<Vec<f64>> = match (&a.configurations, &a.joints) {
        (Some(p), _) => serde_json::from_str(&std::fs::read_to_string(p).map_err(|e| anyhow::anyhow!("{}: {e}", p.display()))?)
            .map_err(|e| anyhow::anyhow!("{}: expected a JSON list of joint-position lists: {e}", p.display()))?,
        (None, Some(q)) => vec![q.clone()],
        (None, None) => vec![vec![0.0; chain.dof()]],
    };
    if let Some((k, q)) = configurations.iter().enumerate().find(|(_, q)| q.len() != chain.dof()) {
        anyhow::bail!(
            "configuration {k} has {} joint positions; the chain {} -> {} has {} movable joints",
            q.len(),
            chain.base,
            a.tip,
            chain.dof()
        );
    }
    // Each pose: x, y, z (m) and the rotation as a quaternion w, x, y, z.
    let poses: Vec<Vec<[f64; 7]>> = configurations
        .iter()
        .map(|q| {
            chain
                .frames(q)
                .iter()
                .map(|f| {
                    let (t, r) = (f.translation.vector, f.rotation);
                    [t.x, t.y, t.z, r.w, r.i, r.j, r.k]
                })
                .collect()
        })
        .collect();
    let out = serde_json::json!({ "base": chain.base, "links": chain.links(), "joints": chain.joint_names(), "poses": poses });
    if a.configurations.is_some() {
        println!("{out}");
    } else {
        println!("{}", serde_json::to_string_pretty(&out)?);
    }
    Ok(())
}
