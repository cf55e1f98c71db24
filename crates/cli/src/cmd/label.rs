//! `planeforge label PROJECT`: serve the labelling and review UI until Ctrl-C.
use anyhow::Context;
use planeforge_core::project::Overrides;
use std::net::{IpAddr, SocketAddr};
use std::path::PathBuf;

#[derive(clap::Args)]
pub struct Args {
    /// Project folder (planeforge.toml; labels are read from and written to PROJECT/labels/).
    pub project: PathBuf,
    /// Port to listen on (0 picks a free one).
    #[arg(long, default_value_t = 8080)]
    pub port: u16,
    /// Address to bind. Anything other than a loopback address exposes the project to the network.
    #[arg(long, default_value = "127.0.0.1")]
    pub host: IpAddr,
    /// Open the UI in the default browser.
    #[arg(long)]
    pub open: bool,
    /// Override a project setting while serving, e.g. `--set propagate.ahead=8` (repeatable; the
    /// keys of planeforge.toml, values in TOML syntax).
    #[arg(long = "set", value_name = "TABLE.KEY=VALUE")]
    pub set: Vec<String>,
}

pub fn run(args: Args) -> anyhow::Result<()> {
    let mut overrides = Overrides::none();
    overrides.assign_all(&args.set).context("--set")?;
    let project = planeforge_web::open(&args.project, &overrides)?;
    if let planeforge_core::project::ScaleState::Unresolved(why) = &project.keys().scale {
        eprintln!("note: the metric scale is not resolved yet ({why}); propagation waits for it");
    }
    if !args.host.is_loopback() {
        eprintln!(
            "warning: binding {} makes the project's labels readable and writable by anyone who can reach this machine",
            args.host
        );
    }
    let addr = SocketAddr::new(args.host, args.port);
    let open = args.open;
    let frames = project.scene().frames.len();
    planeforge_web::run_blocking(project, addr, move |bound, token| {
        let url = format!("http://{bound}/");
        println!("serving {frames} frame(s) at {url}  (Ctrl-C stops)");
        println!("API token for scripts (header X-Planeforge-Token): {token}");
        if open {
            // The URL is built from the bound address only, never from request data.
            let _ = std::process::Command::new("xdg-open").arg(&url).spawn();
        }
    })
    .context("serving the labelling UI")
}
