"""Optional: time R's InvariantCausalPrediction on the benchmark's data (where installed).

R and the package are not project dependencies and cannot be installed from this
project's registries (InvariantCausalPrediction is on CRAN only). Where they are
installed (`Rscript -e 'library(InvariantCausalPrediction)'` works), `run_r_icp` writes the
data to a temporary CSV, runs `ICP(X, Y, ExpInd, alpha, selection = "all")` (every
subset, as the other two test them) once in `Rscript` and reads back its accepted sets
and the seconds `system.time` gives for the ICP call alone (not R's start-up or the CSV
read). CRAN is not reachable from this project's machines: the figure in RESULTS.md came
from R 4.2.2 (Debian's r-base-core) with InvariantCausalPrediction 0.7-1 rebuilt by hand
from the public CRAN mirror on GitHub (mboost, needed only for selection="boosting",
left out); that code is not part of this project. R 0.7-1 multiplies the smallest of the
environments' p-values by K where 0.8, causalicp and icp_rl use K - 1 (Bonferroni over
the K - 1 free comparisons), so it accepts sets with p-values in (alpha (K-1)/K, alpha]
that the others reject: the accepted sets then differ by exactly those.
"""

from __future__ import annotations

import json
import shutil
import subprocess
import tempfile
from pathlib import Path

import numpy as np

_SCRIPT = r"""
suppressMessages(library(InvariantCausalPrediction))
args <- commandArgs(trailingOnly = TRUE)
d <- read.csv(args[1])
p <- ncol(d) - 2
X <- as.matrix(d[, 1:p]); Y <- d[, p + 1]; E <- d[, p + 2]
# every subset, as icp_rl and causalicp test them (R preselects above 8 variables by default)
t <- system.time(res <- ICP(X, Y, E, alpha = as.numeric(args[2]), selection = "all",
                            maxNoVariables = p, maxNoVariablesSimult = p,
                            showAcceptedSets = FALSE, showCompletion = FALSE,
                            stopIfEmpty = FALSE))[["elapsed"]]
# acceptedSets holds column indices of X (1-based), not positions in usedvariables;
# vapply keeps "no set accepted" an empty vector (paste0 would turn it into one "")
sets <- vapply(res$acceptedSets, function(s) paste(s - 1, collapse = " "), "")
cat(sprintf('{"seconds": %.6f, "version": "%s", "accepted": [%s]}\n', t,
            as.character(packageVersion("InvariantCausalPrediction")),
            if (length(sets)) paste0('"', sets, '"', collapse = ", ") else ""))
"""


def r_available() -> bool:
    """Whether Rscript and InvariantCausalPrediction can be used."""
    if shutil.which("Rscript") is None:
        return False
    done = subprocess.run(["Rscript", "-e", "library(InvariantCausalPrediction)"],
                          capture_output=True)
    return done.returncode == 0


def run_r_icp(X: np.ndarray, y: np.ndarray, environments: np.ndarray,
              alpha: float = 0.05) -> dict:
    """Run R's ICP once: dict(seconds, accepted_sets (0-based frozensets), estimate)."""
    with tempfile.TemporaryDirectory() as tmp:
        data = Path(tmp) / "data.csv"
        cols = [f"x{j}" for j in range(X.shape[1])] + ["y", "env"]
        np.savetxt(data, np.column_stack([X, y, environments]), delimiter=",",
                   header=",".join(cols), comments="", fmt="%.17g")
        script = Path(tmp) / "icp.R"
        script.write_text(_SCRIPT)
        out = subprocess.run(["Rscript", str(script), str(data), repr(float(alpha))],
                             capture_output=True, text=True, check=True).stdout
    r = json.loads(out.strip().splitlines()[-1])
    accepted = [frozenset(int(j) for j in s.split()) for s in r["accepted"]]
    # ICP's estimate: the intersection of the accepted sets (empty when none is accepted)
    estimate = frozenset.intersection(*accepted) if accepted else frozenset()
    return dict(seconds=float(r["seconds"]), accepted_sets=accepted, estimate=estimate,
                version=str(r["version"]))
