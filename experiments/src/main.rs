//! `sinsbench-experiments`: regenerates every figure and `docs/experiments.md` from runs
//! of the real services (`all`), runs a chosen experiment, sweeps scenario files or a
//! campaign spec, and runs campaigns on a cluster (`campaign`: Slurm job arrays,
//! Kubernetes indexed jobs).

fn main() -> std::process::ExitCode {
    sinsbench_experiments::program::main()
}
