//! The study commands: `report` (docs/REPRODUCTION.md), `bench` (the step's throughput) and
//! `fidelity` (speed against error).

use std::io::Write;

use mudcrack_store::packings::PackingDir;

use crate::common::{output_dir, print_paths, scene_from};

pub(crate) fn report_cmd(args: &mudcrack_study::report::ReportArgs) -> anyhow::Result<()> {
    let out = mudcrack_study::report::run(args)?;
    let mut stdout = std::io::stdout().lock();
    for (study, v) in &out.verdicts {
        writeln!(stdout, "{study}: {}", v.text())?;
    }
    writeln!(stdout, "wrote {}", out.markdown.display())?;
    drop(stdout);
    print_paths(&out.images)
}

pub(crate) fn bench(args: &mudcrack_study::bench::BenchArgs) -> anyhow::Result<()> {
    let scene = scene_from(args.scene.as_deref(), &args.sets)?;
    output_dir("--packings", &args.packings)?;
    let store = PackingDir::new(&args.packings);
    mudcrack_study::bench::bench(args, &scene, &store).map(|_| ())
}

pub(crate) fn fidelity(args: &mudcrack_study::fidelity::FidelityArgs) -> anyhow::Result<()> {
    let scene = scene_from(args.scene.as_deref(), &args.sets)?;
    output_dir("--out", &args.out)?;
    output_dir("--packings", &args.packings)?;
    let store = PackingDir::new(&args.packings);
    let report = mudcrack_study::fidelity::fidelity(args, &scene, &store)?;
    write!(
        std::io::stdout().lock(),
        "{}",
        mudcrack_study::fidelity::markdown(&report)
    )?;
    Ok(())
}
