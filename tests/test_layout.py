"""The house: layered packages without import cycles, light configuration,
an installable package whose commands work from any directory."""

import os
import shutil
import subprocess
import sys
import tempfile
from pathlib import Path

import pytest

from .conftest import REPO

LINT_IMPORTS = Path(sys.executable).with_name("lint-imports")


def lint_imports(root: Path) -> subprocess.CompletedProcess:
    """import-linter's contracts (pyproject.toml) on the package under ``root``."""
    env = dict(os.environ, PYTHONPATH=str(root))
    return subprocess.run(
        [str(LINT_IMPORTS), "--no-cache"], cwd=root, env=env, capture_output=True, text=True, timeout=300
    )


def test_the_import_layers_and_acyclic_contracts_hold():
    proc = lint_imports(REPO)
    assert proc.returncode == 0, proc.stdout + proc.stderr
    assert "2 kept, 0 broken" in proc.stdout


@pytest.fixture
def package_copy(tmp_path):
    """The package and its import contracts in a scratch directory, to break."""
    shutil.copytree(
        REPO / "softarm_drake", tmp_path / "softarm_drake", ignore=shutil.ignore_patterns("__pycache__")
    )
    shutil.copy(REPO / "pyproject.toml", tmp_path)
    return tmp_path


@pytest.mark.parametrize(
    "module, line, broken",
    [
        # a model importing a command: a cycle across the layers
        ("arm/kinematics.py", "from softarm_drake import simulate  # noqa", "Layers"),
        # two sibling packages of one layer importing each other
        ("planning/scene.py", "import softarm_drake.stations.sim  # noqa", "Layers"),
        # a cycle inside one package (settings <- mpc already)
        ("controllers/settings.py", "import softarm_drake.controllers.mpc  # noqa", "No import cycles"),
    ],
)
def test_a_deliberate_cycle_breaks_a_contract(package_copy, module, line, broken):
    path = package_copy / "softarm_drake" / module
    path.write_text(path.read_text() + f"\n{line}\n")
    proc = lint_imports(package_copy)
    assert proc.returncode != 0, proc.stdout
    verdicts = [ln for ln in proc.stdout.splitlines() if ln.endswith(("KEPT", "BROKEN"))]
    assert any(ln.startswith(broken) and ln.endswith("BROKEN") for ln in verdicts), verdicts


def test_loading_a_scenario_imports_configuration_only():
    """No Drake system of this package, no python-control, OSQP, numba or
    matplotlib: loading a scenario is quick and its errors come fast."""
    code = (
        "import sys, json, inspect\n"
        "from softarm_drake.config.scenario import load_scenario\n"
        "load_scenario(sys.argv[1])\n"
        "from pydrake.systems.framework import LeafSystem, Diagram\n"
        "mine = [(n, m) for n, m in list(sys.modules.items()) if n.startswith('softarm_drake') and m]\n"
        "systems = [f'{n}.{k}' for n, m in mine for k, v in vars(m).items()\n"
        "           if inspect.isclass(v) and issubclass(v, (LeafSystem, Diagram))]\n"
        "print(json.dumps({'modules': sorted(sys.modules), 'systems': systems}))\n"
    )
    for scenario in ("paper_obstacle_tracking.yaml", "rig.yaml", "arm_mpc.yaml"):
        proc = subprocess.run(
            [sys.executable, "-c", code, str(REPO / "diagrams" / scenario)], capture_output=True, text=True
        )
        assert proc.returncode == 0, proc.stderr
        import json

        out = json.loads(proc.stdout)
        heavy = {"control", "osqp", "numba", "matplotlib", "scipy", "ompl", "pydrake.geometry"}
        assert heavy.isdisjoint(out["modules"]), heavy & set(out["modules"])
        assert out["systems"] == [], out["systems"]


def test_numbas_cache_follows_every_edit_of_the_sources(tmp_path):
    """A compiled kernel must not outlive an edit of a function it calls in
    another module: the cache directory is keyed by every module's size and
    mtime, a user's NUMBA_CACHE_DIR is kept, and without a writable home the
    cache goes to the temporary directory."""
    import softarm_drake

    tree = tmp_path / "pkg"
    (tree / "sub").mkdir(parents=True)
    (tree / "a.py").write_text("x = 1\n")
    (tree / "sub" / "b.py").write_text("y = 2\n")
    first = softarm_drake.source_digest(tree)
    assert softarm_drake.source_digest(tree) == first
    (tree / "sub" / "b.py").write_text("y = 3\n")  # same size, new mtime
    os.utime(tree / "sub" / "b.py", ns=(1, 1))
    assert softarm_drake.source_digest(tree) != first
    code = "import os, softarm_drake; print(os.environ['NUMBA_CACHE_DIR'])"
    env = {k: v for k, v in os.environ.items() if k not in ("NUMBA_CACHE_DIR", "XDG_CACHE_HOME")}
    home = tmp_path / "home"
    home.mkdir()
    out = subprocess.run(
        [sys.executable, "-c", code], env=env | {"HOME": str(home)}, capture_output=True, text=True
    )
    digest = softarm_drake.source_digest(Path(softarm_drake.__file__).parent)
    assert out.returncode == 0, out.stderr
    assert out.stdout.strip() == str(
        home / ".cache" / "softarm_drake" / f"numba-{softarm_drake.__version__}-{digest}"
    )
    mine = env | {"HOME": str(home), "NUMBA_CACHE_DIR": str(tmp_path / "mine")}
    out = subprocess.run([sys.executable, "-c", code], env=mine, capture_output=True, text=True)
    assert out.stdout.strip() == str(tmp_path / "mine")
    shutil.rmtree(home / ".cache")
    (home / ".cache").write_text("not a directory")  # an unusable cache root
    out = subprocess.run(
        [sys.executable, "-c", code], env=env | {"HOME": str(home)}, capture_output=True, text=True
    )
    assert out.returncode == 0 and out.stdout.strip().startswith(tempfile.gettempdir()), out


def test_pyproject_lists_every_package():
    """setuptools cannot discover the two mapped data packages, so every
    package is listed by hand: this keeps the list honest."""
    tomllib = pytest.importorskip("tomllib")  # Python >= 3.11
    config = tomllib.loads((REPO / "pyproject.toml").read_text())["tool"]["setuptools"]
    on_disk = {
        ".".join(p.parent.relative_to(REPO).parts)
        for p in (REPO / "softarm_drake").rglob("__init__.py")
        if "__pycache__" not in p.parts
    }
    mapped = set(config["package-dir"])
    assert set(config["packages"]) == on_disk | mapped
    assert config["package-dir"] == {"softarm_drake.diagrams": "diagrams", "softarm_drake.scenes": "planning"}


@pytest.mark.slow
def test_the_wheel_installs_and_its_commands_run_from_another_directory(tmp_path):
    """A non-editable install (a wheel) in a fresh venv, run from a directory
    that is not the checkout: built-in scenario and scene names resolve from
    the installed package, outputs land where --out says."""
    wheels = tmp_path / "wheels"
    subprocess.run(
        [sys.executable, "-m", "pip", "wheel", "--no-deps", "--no-build-isolation", "-q", "-w", wheels, REPO],
        check=True,
        capture_output=True,
        timeout=600,
    )
    (wheel,) = wheels.glob("softarm_drake-*.whl")
    venv = tmp_path / "venv"
    subprocess.run([sys.executable, "-m", "venv", venv], check=True, timeout=300)
    py = venv / "bin" / "python"
    subprocess.run(
        [py, "-m", "pip", "install", "--no-deps", "--no-index", "-q", wheel],
        check=True,
        capture_output=True,
        timeout=600,
    )
    # its dependencies are this test venv's, as a path entry (not a site
    # directory: the checkout's editable-install finder stays out)
    site = subprocess.check_output(
        [py, "-c", "import sysconfig; print(sysconfig.get_paths()['purelib'])"], text=True
    )
    deps = next(p for p in map(Path, sys.path) if (p / "pydrake").is_dir())
    (Path(site.strip()) / "deps.pth").write_text(f"{deps}\n")
    work = tmp_path / "elsewhere"
    work.mkdir()
    env = {k: v for k, v in os.environ.items() if k not in ("PYTHONPATH",)}

    def run(*args, timeout=900):
        return subprocess.run(
            [py, "-m", *map(str, args)], cwd=work, env=env, capture_output=True, text=True, timeout=timeout
        )

    where = run("softarm_drake.__main__")
    assert where.returncode == 0
    origin = subprocess.check_output(
        [py, "-c", "import softarm_drake; print(softarm_drake.__file__)"], cwd=work, env=env, text=True
    )
    assert origin.startswith(site.strip()), origin  # the installed copy, not the checkout
    for args, produced in (
        (
            ("softarm_drake.simulate", "--trials", 1, "--duration", 3, "--out", "sim", "--quiet"),
            "sim/summary.json",
        ),
        (
            (
                "softarm_drake.simulate",
                "--scenario",
                "paper_obstacle_tracking",
                "--duration",
                4,
                "--out",
                "track",
                "--quiet",
            ),
            "track/summary.json",
        ),
        (("softarm_drake.plan", "--scene", "paper_scene", "--out", "plan", "--quiet"), "plan/plan.json"),
        (
            ("softarm_drake.sysid", "--generate", "--methods", "arx", "--out", "sysid", "--quiet"),
            "sysid/sysid.json",
        ),
    ):
        proc = run(*args)
        assert proc.returncode == 0, (args, proc.stderr)
        assert (work / produced).stat().st_size > 0, args
    bad = run("softarm_drake.simulate", "--scenario", "no_such_scenario", "--out", "bad")
    assert bad.returncode == 2 and "built-in: " in bad.stderr and "paper_control_test" in bad.stderr
