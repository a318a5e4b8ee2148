"""The CLI contract of `gearmon params`, `modes` and `simulate`, run as subprocesses; the .npz
holds exactly the listed arrays, and an independent integrator (DOP853) reproduces its
acceleration from M, C, K0, V, F, q0, v0 and the sampled mesh stiffness."""

import json
import subprocess
import sys

import numpy as np
import pytest
from scipy.integrate import solve_ivp

NPZ_ARRAYS = {"t", "fs", "mesh_stiffness", "acceleration", "dofs", "channel", "signal", "tach_indices",
              "M", "C", "K0", "V", "F", "q0", "v0"}


def gearmon(*args):
    return subprocess.run([sys.executable, "-m", "services.cli", *args], capture_output=True, text=True, timeout=120)


def test_params_json_lists_every_parameter_with_value_unit_and_status():
    proc = gearmon("params", "--json")
    assert proc.returncode == 0, proc.stderr
    register = json.loads(proc.stdout)
    assert register["k_max"] == {**register["k_max"], "value": 2.641e7, "unit": "N/m", "status": "given"}
    assert register["motor_torque"]["status"] == "assumed (calibrated)"
    assert register["inertia_motor"]["status"] == "assumed" and register["a1"]["status"] == "derived"
    assert all(set(e) == {"value", "unit", "status", "note"} for e in register.values())
    human = gearmon("params")
    assert human.returncode == 0 and "motor_torque" in human.stdout


def test_modes_json_reports_the_natural_frequencies():
    proc = gearmon("modes", "--json")
    assert proc.returncode == 0, proc.stderr
    modes = json.loads(proc.stdout)
    freqs = modes["frequencies_hz"]
    assert len(freqs) == 10 == len(modes["dofs"]) == len(modes["damping_ratios"])
    assert freqs[0] == pytest.approx(0.0, abs=1e-3) and modes["damping_ratios"][0] is None
    assert freqs[1] == pytest.approx(38.66, abs=0.01) and freqs == sorted(freqs)


@pytest.fixture(scope="module")
def record(tmp_path_factory):
    out = tmp_path_factory.mktemp("sim") / "run.npz"
    proc = gearmon("simulate", "--crack", "0.05", "--duration", "0.01", "--noise-var", "0.001", "--seed", "4", "--out", str(out))
    assert proc.returncode == 0, proc.stderr
    assert "308" in proc.stdout and "samples" in proc.stdout
    with np.load(out) as data:
        return {k: data[k] for k in data.files}


def test_simulate_writes_exactly_the_listed_arrays(record):
    assert set(record) == NPZ_ARRAYS
    n = 308
    assert record["t"].shape == (n,) and record["t"][0] == 0.0 and float(record["fs"]) == 30800.0
    assert record["acceleration"].shape == (n, 10) and record["mesh_stiffness"].shape == (n,)
    assert list(record["dofs"]) == ["x1", "y1", "z1", "theta_m", "theta_1", "x2", "y2", "z2", "theta_2", "theta_r"]
    assert str(record["channel"]) == "y1"
    for name, shape in (("M", (10, 10)), ("C", (10, 10)), ("K0", (10, 10)), ("V", (10,)), ("F", (10,)), ("q0", (10,)), ("v0", (10,))):
        assert record[name].shape == shape, name
    noise = record["signal"] - record["acceleration"][:, 1]
    assert 0.0005 < noise.var() < 0.002  # noisy channel, variance 0.001


def test_an_independent_integrator_reproduces_the_acceleration(record):
    M, C, K0, V, F = (record[k] for k in ("M", "C", "K0", "V", "F"))
    t, k_samples, acc = record["t"], record["mesh_stiffness"], record["acceleration"]
    minv = 1.0 / np.diag(M)

    def k_of(time):  # the trapezoid's corners lie on samples: linear interpolation is exact there
        return np.interp(time, t, k_samples)

    def rhs(time, y):
        q, v = y[:10], y[10:]
        return np.concatenate([v, minv * (F - C @ v - (K0 + k_of(time) * np.outer(V, V)) @ q)])

    n = 100
    sol = solve_ivp(rhs, (t[0], t[n - 1]), np.concatenate([record["q0"], record["v0"]]), method="DOP853",
                    rtol=1e-11, atol=1e-20, t_eval=t[:n])  # fmt: skip
    assert sol.success
    ref = np.array([rhs(ti, yi)[10:] for ti, yi in zip(t[:n], sol.y.T)])
    # Within the Newmark step error at fs: under 8 % of each DOF's amplitude, the same bound as
    # test_gearmodel_ivp (y1 is dominated by its 3 kHz bearing mode, 10 samples per period).
    rel = np.max(np.abs(acc[:n] - ref), axis=0) / np.max(np.abs(ref), axis=0)
    assert np.all(rel < 0.08), rel


@pytest.mark.parametrize(
    "args, word",
    [
        (["--crack", "-0.1", "--duration", "1"], "--crack"),
        (["--crack", "1.0", "--duration", "1"], "--crack"),
        (["--crack", "0", "--duration", "0"], "--duration"),
        (["--crack", "0", "--duration", "1", "--dof", "q7"], "--dof"),
        (["--crack", "0", "--duration", "1", "--noise-var", "-2"], "--noise-var"),
        (["--crack", "0", "--duration", "1", "--antialias", "20000"], "--antialias"),
        (["--crack", "0", "--duration", "1", "--antialias", "9000", "--oversample", "0"], "--oversample"),
        (["--crack", "0", "--duration", "1", "--tach-offset", "1400"], "--tach-offset"),
        (["--crack", "0", "--duration", "1", "--tach-jitter", "-1"], "--tach-jitter"),
        (["--crack", "0", "--duration", "1", "--speed-fluctuation", "-1"], "--speed-fluctuation"),
        (["--crack", "0", "--duration", "1", "--fluctuation-hz", "0"], "--fluctuation-hz"),
        (["--crack", "0", "--duration", "1", "--speed-fluctuation", "1", "--method", "periodic"], "--speed-fluctuation"),
        (["--crack", "0.9", "--duration", "1", "--crack-profile", "smooth"], "--crack"),
    ],
)
def test_bad_arguments_are_one_line_exit_2_and_no_file(tmp_path, args, word):
    out = tmp_path / "x.npz"
    proc = gearmon("simulate", *args, "--out", str(out))
    assert proc.returncode == 2 and proc.stderr.count("\n") == 1 and word in proc.stderr
    assert not out.exists() and list(tmp_path.iterdir()) == []


@pytest.mark.parametrize("where", ["missing-dir/x.npz", "."])
def test_unwritable_output_is_exit_2(tmp_path, where):
    proc = gearmon("simulate", "--crack", "0", "--duration", "0.01", "--out", str(tmp_path / where))
    assert proc.returncode == 2 and proc.stderr.count("\n") == 1 and "--out" in proc.stderr
    assert list(tmp_path.iterdir()) == []


def test_simulate_with_the_realism_flags_writes_what_they_describe(tmp_path):
    out = tmp_path / "real.npz"
    proc = gearmon("simulate", "--crack", "0.05", "--duration", "0.2", "--noise-var", "0.001", "--out", str(out),
                   "--crack-profile", "smooth", "--antialias", "10000", "--tach-offset", "3", "--noise-colour", "pink",
                   "--method", "periodic")
    assert proc.returncode == 0, proc.stderr
    assert "Realism: crack_profile smooth, antialias 10000.0, tach_offset 3.0, noise_colour pink." in proc.stdout
    with np.load(out) as data:
        assert list(data["tach_indices"]) == [3 + 1400 * i for i in range(5)]
        k = data["mesh_stiffness"]
    paper = tmp_path / "paper.npz"
    assert gearmon("simulate", "--crack", "0.05", "--duration", "0.2", "--out", str(paper), "--method", "periodic").returncode == 0
    with np.load(paper) as data:
        assert list(data["tach_indices"]) == [1400 * i for i in range(5)]
        assert np.max(np.abs(np.diff(k))) < np.max(np.abs(np.diff(data["mesh_stiffness"])))  # no crack edge
