"""The lean install (``pip install -e .``, no extras) runs the main job: train, evaluate,
equations, prune and reproduce with its report; a flag that needs an extra names it.

Each command runs in a fresh interpreter where the extras' packages cannot be imported (their
``sys.modules`` entries set to ``None``, so ``import ray`` raises ``ImportError`` as it does
where ray is not installed).
"""

import subprocess
import sys

import pytest

#: The packages of the extras (tb, ray, sb3, distill) and of dev alone.
EXTRAS = ("tensorboard", "ray", "stable_baselines3", "pysindy", "sklearn", "mkdocs", "hypothesis")

_RUN = (
    "import sys\n"
    "for name in {extras!r}:\n"
    "    sys.modules[name] = None\n"
    "from sparsepolicy.cli import main\n"
    "code = main(sys.argv[1:])\n"
    "leaked = sorted(n for n in {extras!r} if sys.modules.get(n) is not None)\n"
    "assert not leaked, leaked\n"
    "sys.exit(code)\n"
)


def lean(*argv: str) -> subprocess.CompletedProcess:
    """``sparsepolicy argv`` without the extras (one torch thread, as every command)."""
    command = [sys.executable, "-c", _RUN.format(extras=EXTRAS), *argv]
    return subprocess.run(command, capture_output=True, text=True, timeout=600)


@pytest.fixture(scope="module")
def study(tmp_path_factory):
    out = tmp_path_factory.mktemp("lean") / "study"
    argv = ["reproduce", "--env", "cdr", "--preset", "smoke", "--agents", "l0-poly-td3"]
    done = lean(*argv, "--seeds", "1,", "--prune", "2", "--out", str(out), "--quiet")
    assert done.returncode == 0, done.stderr
    return out


def test_reproduce_writes_its_report_without_the_extras(study):
    for name in ("report.md", "report.html", "results.csv", "verdicts.csv"):
        assert (study / name).stat().st_size > 0, name
    assert "<svg" in (study / "report.html").read_text()  # laws drawn without extras


def test_evaluate_equations_and_prune_run_without_the_extras(study, tmp_path):
    run = study / "runs" / "cdr" / "l0-poly-td3" / "seed-1"
    done = lean("evaluate", str(run), "--n", "2", "--quiet")
    assert done.returncode == 0 and "extrapolation" in done.stdout, done.stderr
    done = lean("equations", str(run))
    assert done.returncode == 0 and done.stdout.startswith("a1 = tanh("), done.stderr
    done = lean("prune", str(run), "--terms", "3", "--episodes", "8", "--out", str(tmp_path / "p"))
    assert done.returncode == 0, done.stderr
    assert "pip install 'sparsepolicy[tb]'" in done.stderr  # said once: no tb/ events


def test_a_flag_that_needs_an_extra_names_it(tmp_path):
    argv = ["sweep", "--env", "cdr", "--preset", "smoke", "--agents", "l0-poly-td3"]
    done = lean(*argv, "--seeds", "1,", "--backend", "ray", "--out", str(tmp_path), "--quiet")
    assert done.returncode == 2
    assert "pip install 'sparsepolicy[ray]'" in done.stderr
