"""The one PDE registry: a PDE defined outside the package goes through every door."""

import subprocess
import sys
import textwrap

import gymnasium as gym
import numpy as np
import pytest
import torch
from gymnasium.utils.env_checker import check_env

import sparsepolicy
from sparsepolicy.envs import (
    ParameterSpace,
    ParametricPDE,
    PDECheckError,
    PeriodicGrid,
    Timeline,
    check_pde,
    entry_for_id,
    gaussian_actuators,
    make_vec,
    pde_entry,
    registered_pdes,
)
from sparsepolicy.envs import registry as registry_module
from sparsepolicy.experiments import preset


class Heat(ParametricPDE):
    """y_t = kappa y_xx + u on [0, 2 pi): every mode decays like exp(-kappa k^2 t)."""

    presets = {"default": {"episodes": 40}}  # noqa: RUF012 (class data, as a user writes it)

    def __init__(self, n_points: int = 32):
        self.grid = PeriodicGrid(n_points=n_points, length=2 * np.pi)
        self.parameters = ParameterSpace(
            names=("kappa",),
            low=(0.05,),
            high=(0.5,),
            grid=((0.1, 0.2, 0.3),),
            obs_scale=(0.1,),
            test_points={"interpolation": (0.25,), "extrapolation": (0.45,)},
        )
        self.timeline = Timeline(dt=0.1, warmup_steps=0, steps_per_action=1, n_control_steps=20)
        self.sensor_indices = np.array([4, 12, 20, 28]) * n_points // 32
        self.actuators = gaussian_actuators(self.grid, self.sensor_indices, 1.5)
        self.action_scale = 0.5
        self.blowup_bound = 100.0
        self._k2 = torch.as_tensor(self.grid.wavenumbers**2)[None, :]

    def linear_symbol(self, mu):
        return -mu[:, :1] * self._k2

    def initial_condition(self, rng):
        return rng.uniform(0.5, 1.5) * np.cos(self.grid.x) + 0.2 * np.sin(3 * self.grid.x)


@pytest.fixture
def isolated_registry(monkeypatch):
    """Registrations made by a test vanish after it (gymnasium's registry too)."""
    monkeypatch.setattr(registry_module, "_REGISTRY", dict(registry_module._REGISTRY))
    monkeypatch.setattr(gym.envs.registration, "registry", dict(gym.registry))
    monkeypatch.setattr(gym, "registry", gym.envs.registration.registry)


def test_a_registered_pde_is_an_env_a_vector_env_and_a_config(isolated_registry):
    entry = sparsepolicy.register_pde("heat", Heat)
    assert "heat" in registered_pdes() and entry_for_id(entry.env_id) is entry
    assert entry.env_id == "sparsepolicy/Heat-v0"
    env = gym.make(entry.env_id)
    check_env(env.unwrapped, skip_render_check=True)
    assert env.spec.max_episode_steps == 20
    vec = make_vec(entry.env_id, 3, autoreset_mode="Disabled")
    obs, start = vec.reset(seed=0, options={"mu": [0.25]})
    assert obs.shape == (3, 5) and obs.dtype == np.float32
    # the exact solver is the default of a linear PDE: mode k decays like exp(-kappa k^2 t)
    _, _, _, _, info = vec.step(np.zeros((3, 4), np.float32))
    x, (a, b) = vec.pde.grid.x, (start["state"][0, 0], 0.2)
    exact = a * np.exp(-0.025) * np.cos(x) + b * np.exp(-9 * 0.025) * np.sin(3 * x)
    assert np.max(np.abs(info["state"][0] - exact)) < 1e-12
    # presets: the generic ones, with the PDE's own merged over them
    assert preset("default", "heat").episodes == 40
    assert preset("smoke", "heat").episodes == 16
    assert preset("default", "heat").learner_time_limit == "bootstrap"  # the generic auto


def test_names_and_ids_are_unique_and_errors_name_what_is_wrong(isolated_registry):
    sparsepolicy.register_pde("heat", Heat)
    with pytest.raises(ValueError, match="a PDE named 'heat' is registered already"):
        sparsepolicy.register_pde("heat", Heat)
    with pytest.raises(ValueError, match="gymnasium id 'sparsepolicy/Heat-v0' belongs to PDE"):
        sparsepolicy.register_pde("heat2", Heat)
    sparsepolicy.register_pde("heat2", Heat, env_id="mylab/Heat-v1")
    with pytest.raises(ValueError, match="PDE name must be"):
        sparsepolicy.register_pde("two words", Heat)
    # "auto" means something to the experiments, which name a key they do not know
    sparsepolicy.register_pde("heat3", Heat, auto={"horizon": 5}, env_id="mylab/Heat-v3")
    with pytest.raises(ValueError, match=r"env: PDE 'heat3': unknown auto keys \['horizon'\]"):
        preset("smoke", "heat3")
    with pytest.raises(ValueError, match="no PDE named 'navier-stokes'; registered: "):
        pde_entry("navier-stokes")
    with pytest.raises(ValueError, match="env: no PDE named 'navier-stokes'"):
        preset("smoke", "navier-stokes")
    with pytest.raises(
        ValueError, match=r"preset must be one of \['default', 'fast', 'paper', 'smoke'\]"
    ):
        preset("long", "heat")


def test_a_pde_missing_an_attribute_fails_where_it_is_built():
    class Incomplete(Heat):
        def __init__(self):
            super().__init__()
            del self.blowup_bound

    with pytest.raises(TypeError, match=r"Incomplete must set \['blowup_bound'\]"):
        Incomplete()

    class BadSensors(Heat):
        def __init__(self):
            super().__init__()
            self.sensor_indices = np.array([0, 40])

    with pytest.raises(ValueError, match=r"sensor_indices must lie in \[0, 32\)"):
        BadSensors()


#: Control steps of the registry-wide check_pde: CDR's whole episode, the shortest built-in
#: one (each PDE's own tests check its whole episode; ks-88's alone takes 10 s).
CHECK_STEPS = 50


#: Registry-wide checks that run only with ``-m slow``: those of the 64 x 64 grids, ks2d-16x16's
#: (19 s) and the HydroGym Kolmogorov flows' (30 s or more); their own tests step them and
#: check their physics in the default run (tests/envs/test_2d_scale.py,
#: tests/envs/test_kolmogorov_hydrogym.py).
SLOW_CHECKS = {"ks2d-16x16", "kolmogorov-hydrogym", "kolmogorov-hydrogym-modal"}


@pytest.mark.parametrize(
    "name",
    [pytest.param(n, marks=pytest.mark.slow) if n in SLOW_CHECKS else n for n in registered_pdes()],
)
def test_every_registered_pde_passes_check_env_and_check_pde(name):
    entry = pde_entry(name)
    env = gym.make(entry.env_id)
    check_env(env.unwrapped, skip_render_check=True)
    assert env.spec.max_episode_steps == entry.pde.timeline.n_control_steps
    check_pde(name, max_episode_steps=min(CHECK_STEPS, entry.pde.timeline.n_control_steps))


def test_check_pde_passes_a_user_pde_and_names_a_blow_up():
    check_pde(Heat())

    class Unstable(Heat):
        def linear_symbol(self, mu):  # anti-diffusion: y_t = -kappa y_xx grows high modes
            return mu[:, :1] * self._k2

    with pytest.raises(PDECheckError) as err:
        check_pde(Unstable())
    text = str(err.value)
    assert "zero action: blows up at training box, high corner mu=[0.3]" in text
    assert "all +1: blows up" in text and "all -1: blows up" in text


def test_a_pde_in_the_users_module_is_found_by_its_import_path(tmp_path, isolated_registry):
    (tmp_path / "mylab_pdes.py").write_text(
        textwrap.dedent(
            """
            from sparsepolicy.envs import KuramotoSivashinsky

            class ShortKS(KuramotoSivashinsky):
                presets = {"smoke": {"episodes": 8}}
            """
        )
    )
    sys.path.insert(0, str(tmp_path))
    try:
        entry = pde_entry("mylab_pdes:ShortKS")
        assert entry.env_id == "sparsepolicy/ShortKS-v0"
        assert preset("smoke", "mylab_pdes:ShortKS").episodes == 8
        with pytest.raises(ValueError, match="module 'mylab_pdes' has no 'Long'"):
            pde_entry("mylab_pdes:Long")
        with pytest.raises(ValueError, match="cannot import 'nowhere_pdes'"):
            pde_entry("nowhere_pdes:X")
    finally:
        sys.path.remove(str(tmp_path))
        sys.modules.pop("mylab_pdes", None)


def test_a_pde_in_the_working_directory_leaves_sys_path_alone_and_reaches_sweep_workers(
    tmp_path, monkeypatch, isolated_registry
):
    from sparsepolicy.experiments.sweep import plan_jobs, run_sweep

    # a console script's sys.path lacks the working directory, where --env finds ./cwd_pdes.py
    (tmp_path / "cwd_pdes.py").write_text(
        "from sparsepolicy.envs import KuramotoSivashinsky\n"
        "class ShortKS(KuramotoSivashinsky):\n    pass\n"
    )
    monkeypatch.chdir(tmp_path)
    monkeypatch.setattr(sys, "path", [p for p in sys.path if p not in ("", str(tmp_path))])
    before = list(sys.path)
    try:
        entry = pde_entry("cwd_pdes:ShortKS")
        assert sys.path == before
        assert entry.registration() == {"origin": str(tmp_path)}
        # the spawned workers start with this sys.path and import the module from the origin
        overrides = {"episodes": 8, "max_episode_steps": 5, "validation_episodes": 1}
        jobs = plan_jobs("cwd_pdes:ShortKS", ["td3"], [1], "smoke", tmp_path / "sweep", overrides)
        [result] = run_sweep(jobs, workers=1)
        assert result.status == "trained", result.error
        assert sys.path == before
    finally:
        sys.modules.pop("cwd_pdes", None)


def test_an_installed_package_contributes_pdes_through_its_entry_points(tmp_path):
    # a real distribution on the path, as pip would install it: metadata + entry points
    (tmp_path / "heatpkg.py").write_text(
        "from sparsepolicy.envs import ConvectionDiffusionReaction\n"
        "class Installed(ConvectionDiffusionReaction):\n    pass\n"
    )
    info = tmp_path / "heatpkg-1.0.dist-info"
    info.mkdir()
    (info / "METADATA").write_text("Metadata-Version: 2.1\nName: heatpkg\nVersion: 1.0\n")
    (info / "entry_points.txt").write_text(
        "[sparsepolicy.pdes]\ninstalled-cdr = heatpkg:Installed\nbroken = nowhere_pkg:Missing\n"
    )
    code = (
        "import sparsepolicy.envs as e; entry = e.pde_entry('installed-cdr'); "
        "print(entry.env_id, 'installed-cdr' in e.registered_pdes())"
    )
    out = subprocess.run(
        [sys.executable, "-c", code],
        cwd=tmp_path,
        env={"PYTHONPATH": str(tmp_path), "PATH": ""},
        capture_output=True,
        text=True,
        check=True,
    )
    assert out.stdout.split() == ["sparsepolicy/Installed-v0", "True"]
    # a broken plugin is named in a warning and does not take the others down
    assert "PDE entry point 'broken' (nowhere_pkg:Missing) could not be registered" in out.stderr


def test_a_pde_registered_at_run_time_goes_through_train_evaluate_sweep_and_report(
    tmp_path, isolated_registry
):
    from sparsepolicy.experiments import train
    from sparsepolicy.experiments.evaluate import evaluate_run
    from sparsepolicy.experiments.report import reproduce

    sparsepolicy.register_pde("heat", Heat)
    run = train(preset("smoke", "heat", max_episode_steps=10), tmp_path / "run")
    rows = evaluate_run(run)
    assert {r["set"] for r in rows} == {"validation", "interpolation", "extrapolation"}
    assert all(np.isfinite(r["c1"]) for r in rows)
    # the sweep's workers are fresh interpreters: the job carries the registration
    report = reproduce(
        "heat", "smoke", tmp_path / "study", agents=("l0-poly-td3",), seeds=(1,), prune_terms=2
    )
    text = report.read_text()
    assert "| l0-poly-td3 |" in text and "| l0-poly-td3+prune2 |" in text
