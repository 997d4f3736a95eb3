//! `posefm eval`: ATE, RPE and the consistency of the covariances, as evo computes them.

use std::path::{Path, PathBuf};

use clap::ValueEnum;
use posefm::eval::consistency::{self, PairEstimates};
use posefm::eval::{self, Align};
use posefm::io::trajectory::{self, TrajFormat};
use posefm::{Error, Result};

use crate::console::{inform, out};
use crate::value;

#[derive(clap::Args)]
// An estimate, --est or --run; --plot needs covariances, --cov or --run.
#[command(group(clap::ArgGroup::new("estimate").required(true).args(["est", "run"])))]
#[command(group(clap::ArgGroup::new("covariances").multiple(true).args(["cov", "run"])))]
pub struct EvalArgs {
    /// Reference (ground-truth) trajectory.
    #[arg(long = "ref", short, value_name = "FILE")]
    reference: PathBuf,
    /// Estimated trajectory.
    #[arg(long, short, value_name = "FILE")]
    est: Option<PathBuf>,
    /// Covariances of the estimate's relative motions (a run's covariances.csv): evaluate the
    /// uncertainty too. The motions are the relative poses of --est between the pairs'
    /// frames, so --est must be at the scale the covariances describe (the trajectory of a
    /// run without ground truth); for a run's folder take --run.
    #[arg(long, value_name = "FILE", conflicts_with = "run")]
    cov: Option<PathBuf>,
    /// A run's output folder: its trajectory.tum (trajectory.kitti when --ref is KITTI) as
    /// --est, and the uncertainty of the raw motions of motions.csv with covariances.csv.
    #[arg(long, value_name = "DIR")]
    run: Option<PathBuf>,
    /// Write the reliability diagram of the covariances as a 1000x1000 PNG: observed against
    /// nominal probability of the NEES regions at 10 levels, rotation, translation and pose,
    /// with the diagonal a calibrated estimator follows (needs --cov or --run).
    #[arg(long, value_name = "FILE", requires = "covariances")]
    plot: Option<PathBuf>,
    /// Format of both files [default: from the first data line: 8 values TUM, 12 KITTI].
    #[arg(long, value_enum)]
    format: Option<FormatArg>,
    /// Alignment of the estimate to the reference before errors are taken: sim3 (Umeyama with
    /// scale, `evo_ape -a -s`), se3 (without scale, `-a`) or none.
    #[arg(long, value_enum, default_value_t = AlignArg::Sim3)]
    align: AlignArg,
    /// Largest timestamp difference, in seconds, for associating TUM poses (evo's default).
    #[arg(
        long,
        value_name = "SECONDS",
        default_value_t = posefm::io::association::MAX_DIFF,
        value_parser = value::seconds,
        allow_negative_numbers = true
    )]
    max_diff: f64,
    /// Print {"ate":{"rmse","mean","median","max","std"},"rpe":{"trans_rmse","rot_rmse_deg",
    /// "rot_rmse_are"},"scale","poses","gt_scaled":{"ate","rpe","scale","poses"}} as JSON
    /// instead of text (rot_rmse_are: evo's rot_part ||R - I||_F, the published tables' ARE;
    /// gt_scaled: the paper's protocol, each relative motion of the estimate rescaled to the
    /// reference's translation norm, composed, Sim(3)-aligned); with --cov or --run also "uncertainty":
    /// {"pairs","regularised","nees":{G:{"mean","median","chi2_mean","chi2_median"}},
    /// "coverage":{"sigma","nominal","tx".."rz",G},"spearman":{"translation","rotation"},
    /// "reliability":{"nominal",G}}, G = rotation, translation, pose. When the reference
    /// positions are static or collinear (two poses, a straight line) no alignment is
    /// possible: the errors are then of the unaligned estimate, "scale" is 1 and
    /// "alignment_skipped" says why (a warning too; the exit code stays 0).
    #[arg(long)]
    json: bool,
}

#[derive(Clone, Copy, ValueEnum)]
enum FormatArg {
    Tum,
    Kitti,
}

#[derive(Clone, Copy, ValueEnum)]
enum AlignArg {
    Sim3,
    Se3,
    None,
}

pub fn run(args: EvalArgs) -> Result<()> {
    let format = args.format.map(|f| match f {
        FormatArg::Tum => TrajFormat::Tum,
        FormatArg::Kitti => TrajFormat::Kitti,
    });
    let align = match args.align {
        AlignArg::Sim3 => Align::Sim3,
        AlignArg::Se3 => Align::Se3,
        AlignArg::None => Align::None,
    };
    if let Some(plot) = &args.plot {
        let dir = plot
            .parent()
            .filter(|d| !d.as_os_str().is_empty())
            .unwrap_or(Path::new("."));
        posefm::io::check_writable_dir(dir, "folder of --plot")?;
    }
    let reference = trajectory::read(&args.reference, format).map_err(given_by("--ref"))?;
    let (est_path, est_format, est_flag) = match (&args.run, &args.est) {
        (Some(dir), _) => {
            let name = match reference.stamps {
                Some(_) => "trajectory.tum",
                None => "trajectory.kitti",
            };
            (dir.join(name), None, "--run")
        }
        (None, Some(est)) => (est.clone(), format, "--est"),
        (None, None) => return Err(Error::Invalid("give --est FILE or --run DIR".into())),
    };
    let estimate = trajectory::read(&est_path, est_format).map_err(given_by(est_flag))?;
    let (r, e) = (
        args.reference.display().to_string(),
        est_path.display().to_string(),
    );
    let mut metrics = eval::evaluate_files(&reference, &estimate, align, args.max_diff, (&r, &e))?;
    let pairs = match (&args.run, &args.cov) {
        (Some(dir), _) => Some(PairEstimates::read_run(dir).map_err(given_by("--run"))?),
        (None, Some(cov)) => Some(PairEstimates::read_covariances(cov).map_err(given_by("--cov"))?),
        (None, None) => None,
    };
    if let Some(pairs) = pairs {
        let u =
            consistency::evaluate_pairs(&pairs, &estimate, &reference, args.max_diff, (&e, &r))?;
        if let Some(plot) = &args.plot {
            let title = format!("posefm: reliability of {}", pairs.origin);
            posefm::io::write_atomic(plot, &u.reliability_png(&title)?)?;
            inform(&format!(
                "wrote {} (reliability diagram, 1000x1000)",
                plot.display()
            ));
        }
        metrics.uncertainty = Some(u);
    }
    warn_if_unaligned(&metrics);
    if args.json {
        out(&format!("{}\n", metrics.json(false)))?;
    } else {
        let mut text = metrics.summary(align);
        if let Some(u) = &metrics.uncertainty {
            text.push_str(&u.summary());
        }
        out(&text)?;
    }
    Ok(())
}

/// A ground truth too degenerate to align to (static, collinear, two frames) still gives
/// metrics, of the unaligned estimate; the user hears why.
pub fn warn_if_unaligned(metrics: &eval::Metrics) {
    if let Some(why) = &metrics.alignment_skipped {
        eprintln!("warning: {why}; ATE and RPE are of the unaligned estimate");
    }
}

/// A file that cannot be read, with the flag that named it in front (`--est nosuch.tum: No
/// such file or directory`); the library's error has no flag to name.
fn given_by(flag: &'static str) -> impl Fn(Error) -> Error {
    move |e| match e {
        Error::Io { .. } => Error::Invalid(format!("{flag} {e}")),
        e => e,
    }
}
