"""The rrlqr command line: outputs and one-line errors with exit codes."""

import csv
import io
import json
import shutil
import subprocess
import sys
import sysconfig
from pathlib import Path

import numpy as np
import pytest

from rrlqr import design, examples, load_gain
from rrlqr.cli import c_prefix, gain_digest, main


def console_script(name):
    """The installed console script ``name`` of this environment (next to the interpreter)."""
    found = shutil.which(name, path=sysconfig.get_path("scripts")) or shutil.which(
        name, path=str(Path(sys.executable).parent))
    assert found, f"console script {name} is not installed"
    return found


RRLQR = console_script("rrlqr")


def run(*argv):
    return subprocess.run([RRLQR, *argv], capture_output=True, text=True)


def test_design_json_has_the_documented_keys(capsys):
    assert main(["design", "--example", "quadrotor", "--format", "json"]) == 0
    out = json.loads(capsys.readouterr().out)
    keys = ("K", "P", "L", "iterations", "residual", "spectral_radius", "form", "mu", "dt", "model_sha256")
    assert all(key in out for key in keys)
    K = np.array(out["K"])
    assert K.shape == (4, 8) and np.abs(K - examples.K_PAPER_QUADROTOR).max() < 1.0
    assert out["spectral_radius"] < 1.0 and out["form"] == "closed" and out["mu"] == 1e10


def test_a_gain_file_records_the_weights_it_was_designed_with(tmp_path, capsys):
    """``rrlqr design`` writes Q and R; load_gain reads them back from there, from a ``weights`` section or
    from a tuned file's ``knobs``; export carries them; a file without them gives None."""
    gain = tmp_path / "gain.json"
    assert main(["design", "--example", "quadrotor", "--format", "json", "--output", str(gain)]) == 0
    ex = examples.quadrotor()
    g = load_gain(gain)
    np.testing.assert_array_equal(g.Q, ex.weights.Q)
    np.testing.assert_array_equal(g.R, ex.weights.R)
    data = json.loads(gain.read_text())
    Q, R = data.pop("Q"), data.pop("R")
    for where in ("weights", "knobs"):
        other = tmp_path / f"{where}.json"
        other.write_text(json.dumps({**data, where: {"Q": Q, "R": R}}))
        np.testing.assert_array_equal(load_gain(other).Q, ex.weights.Q)
    bare = tmp_path / "bare.json"
    bare.write_text(json.dumps(data))
    assert load_gain(bare).Q is None and load_gain(bare).R is None
    assert main(["export", str(gain), "--format", "json"]) == 0
    exported = json.loads(capsys.readouterr().out)
    assert exported["Q"] == Q and exported["R"] == R


def test_design_horizon_gives_the_sequence(capsys):
    assert main(["design", "--example", "paper1", "--horizon", "7", "--format", "json"]) == 0
    out = json.loads(capsys.readouterr().out)
    assert len(out["K_sequence"]) == 7 and out["K"] == out["K_sequence"][0]


def test_design_rho_and_overrides_match_the_library(capsys):
    assert main(["design", "--example", "paper1", "--rho", "1.3", "--mu", "10", "--beta", "1.3",
                 "--format", "json"]) == 0
    out = json.loads(capsys.readouterr().out)
    ex = examples.paper1()
    r = design(ex.model.scaled(1.3), ex.weights, form="block", mu=10.0, beta=1.3)
    np.testing.assert_allclose(out["K"], r.K)


@pytest.mark.parametrize("fmt", ["csv", "npz", "text", "c"])
def test_design_formats_and_export(tmp_path, fmt, capsys):
    gain = tmp_path / "gain.json"
    assert main(["design", "--example", "paper1", "--format", "json", "--output", str(gain)]) == 0
    K = np.array(json.loads(gain.read_text())["K"])
    out = tmp_path / f"out.{fmt}"
    assert main(["design", "--example", "paper1", "--format", fmt, "--output", str(out)]) == 0
    if fmt == "csv":
        np.testing.assert_allclose(_read_csv(out.read_text())[2], K)
    elif fmt == "npz":
        np.testing.assert_allclose(np.load(out)["K"], K)
    else:
        assert out.read_text().strip()
    assert main(["export", str(gain), "--format", "csv"]) == 0
    np.testing.assert_allclose(_read_csv(capsys.readouterr().out)[2], K)


def _read_csv(text):
    """(state names, input names, K) from the exported CSV: a header row, then one row per input."""
    rows = list(csv.reader(io.StringIO(text)))
    assert rows[0][0] == "input"
    return rows[0][1:], [r[0] for r in rows[1:]], np.array([[float(v) for v in r[1:]] for r in rows[1:]])


def test_model_file_json_and_toml(tmp_path, capsys):
    ex = examples.paper1()
    data = {"F0": ex.model.F0.tolist(), "G0": ex.model.G0.tolist(), "F": ex.model.F.tolist(),
            "G": ex.model.G.tolist(), "Q": np.eye(4).tolist(), "R": [[1.0]], "mu": 1e5, "beta": 1.2,
            "form": "block"}
    jf = tmp_path / "m.json"
    jf.write_text(json.dumps(data))
    assert main(["design", "--model", str(jf), "--format", "json"]) == 0
    kj = json.loads(capsys.readouterr().out)["K"]
    tf = tmp_path / "m.toml"
    tf.write_text("\n".join(f"{k} = {json.dumps(v)}" for k, v in data.items()))
    assert main(["design", "--model", str(tf), "--format", "json"]) == 0
    np.testing.assert_allclose(json.loads(capsys.readouterr().out)["K"], kj)
    np.testing.assert_allclose(kj, design(ex.model, ex.weights, form="block", mu=1e5, beta=1.2).K)


@pytest.mark.parametrize(("key", "meant"), [("mu_bar", "mu"), ("betta", "beta"), ("q", "Q"),
                                            ("stats", "states")])
def test_a_model_file_key_not_known_is_refused_with_the_key_meant(tmp_path, key, meant):
    """Item 3: one rule for every file of settings: an unknown key is an error naming the likely key."""
    ex = examples.paper1()
    data = {"F0": ex.model.F0.tolist(), "G0": ex.model.G0.tolist(), "F": ex.model.F.tolist(),
            "G": ex.model.G.tolist(), "Q": np.eye(4).tolist(), "R": [[1.0]], "form": "block", key: 1.0}
    for f in (tmp_path / "m.json", tmp_path / "m.toml"):
        f.write_text(json.dumps(data) if f.suffix == ".json"
                     else "\n".join(f"{k} = {json.dumps(v)}" for k, v in data.items()))
        p = run("design", "--model", str(f))
        assert p.returncode == 2 and p.stdout == "" and p.stderr.count("\n") == 1, p.stderr
        assert (f"the model file {f} has unknown key {key!r} (did you mean {meant!r}?); known keys: F, F0"
                in p.stderr)
    del data[key]
    (tmp_path / "ok.json").write_text(json.dumps({**data, "identification": {}, "tuning": {}}))
    assert run("design", "--model", str(tmp_path / "ok.json"), "--mu", "10").returncode == 0


def test_margin_json_with_progress_on_stderr():
    p = run("margin", "--example", "paper1", "--mu", "1", "--format", "json")
    assert p.returncode == 0, p.stderr
    assert abs(json.loads(p.stdout)["rho_bar"] - 1.20730) < 2e-3
    assert "margin" in p.stderr  # the progress bar


BAD_MODELS = {
    "ragged": '{"F0": [[1, 0], [0]], "G0": [[1], [0]], "F": [[[0, 0], [0, 0]]], "G": [[[0], [0]]], '
              '"Q": [[1, 0], [0, 1]], "R": [[1]], "mu": 1}',
    "mismatch": '{"F0": [[1, 0], [0, 1]], "G0": [[1], [0], [0]], "F": [[[0, 0], [0, 0]]], "G": [[[0], [0]]], '
                '"Q": [[1, 0], [0, 1]], "R": [[1]], "mu": 1}',
    "nan": '{"F0": [[NaN, 0], [0, 1]], "G0": [[1], [0]], "F": [[[0, 0], [0, 0]]], "G": [[[0], [0]]], '
           '"Q": [[1, 0], [0, 1]], "R": [[1]], "mu": 1}',
    "q_not_pd": '{"F0": [[1, 0], [0, 1]], "G0": [[1], [0]], "F": [[[0, 0], [0, 0]]], "G": [[[0], [0]]], '
                '"Q": [[1, 0], [0, -1]], "R": [[1]], "mu": 1}',
    "r_not_pd": '{"F0": [[1, 0], [0, 1]], "G0": [[1], [0]], "F": [[[0, 0], [0, 0]]], "G": [[[0], [0]]], '
                '"Q": [[1, 0], [0, 1]], "R": [[0]], "mu": 1}',
    "malformed": '{"F0": [[1, 0], [0, 1]',
    "missing": '{"F0": [[1, 0], [0, 1]]}',
}


@pytest.mark.parametrize("case", sorted(BAD_MODELS))
def test_bad_model_files_fail_in_one_line(tmp_path, case):
    f = tmp_path / "bad.json"
    f.write_text(BAD_MODELS[case])
    p = run("design", "--model", str(f))
    assert p.returncode == 2
    assert len(p.stderr.strip().splitlines()) == 1 and "Traceback" not in p.stderr
    assert p.stdout == ""


@pytest.mark.parametrize(
    ("argv", "needle"),
    [
        (["design", "--example", "nope"], "unknown example"),
        (["design", "--example", "paper1", "--beta", "1.0"], "beta must be"),
        (["design", "--example", "paper1", "--mu", "-1"], "mu must be"),
        (["design", "--example", "quadrotor", "--beta", "1.5"], "block form only"),
        (["design", "--model", "/nonexistent/model.json"], "cannot read"),
        (["design"], "required"),
        (["design", "--example", "paper1", "--format", "npz"], "needs --output"),
    ],
)
def test_bad_arguments_fail_in_one_line(argv, needle):
    p = run(*argv)
    assert p.returncode == 2, p.stderr
    assert len(p.stderr.strip().splitlines()) == 1 and needle in p.stderr


def test_non_convergence_exit_code_3():
    p = run("design", "--example", "quadrotor", "--max-iter", "3")
    assert p.returncode == 3 and "residual" in p.stderr and len(p.stderr.strip().splitlines()) == 1


@pytest.mark.parametrize(("argv", "needle"), [
    (["design", "--example", "paper1", "--tol", "nan"], "tol must be"),
    (["design", "--example", "paper1", "--max-iter", "0"], "max_iter must be"),
    (["margin", "--example", "paper1", "--rho-max", "-1"], "--rho-max must be"),
])
def test_bad_numeric_options_fail_before_any_work(argv, needle):
    p = run(*argv)
    assert p.returncode == 2 and needle in p.stderr and p.stderr.count("\n") == 1


def test_margin_beyond_the_search_limit_says_at_least(tmp_path):
    """A model whose vertices vanish is robust for every rho: the margin is only bounded by --rho-max."""
    f = tmp_path / "robust.json"
    f.write_text(json.dumps({"F0": [[0.5]], "G0": [[1.0]], "F": [[[0.0]]], "G": [[[0.0]]], "Q": [[1.0]],
                             "R": [[1.0]], "mu": 1.0}))
    p = run("margin", "--model", str(f), "--rho-max", "2", "--rho-step", "0.5")
    assert p.returncode == 0, p.stderr
    assert p.stdout.startswith("rho_bar at least 2 (the search limit --rho-max")
    assert "inf" not in p.stdout
    p = run("margin", "--model", str(f), "--rho-max", "2", "--rho-step", "0.5", "--format", "json")
    out = json.loads(p.stdout)
    assert out["reached_limit"] is True and out["rho_bar"] == 2.0 and out["rho_unstable"] is None


def _gain_file(tmp_path, name, *argv):
    out = tmp_path / name
    p = run("design", *argv, "--format", "json", "--output", str(out))
    assert p.returncode == 0, p.stderr
    return out


def test_montecarlo_gain_must_fit_example2(tmp_path):
    """One compatibility rule (rrlqr.check_gain_for_model): shape, dt, rho and the model hash."""
    fits = _gain_file(tmp_path, "q.json", "--example", "quadrotor", "--method", "doubling")
    p = run("montecarlo", "--gain", str(fits), "--runs", "2", "--steps", "5", "--no-progress",
            "--format", "json")
    assert p.returncode == 0, p.stderr
    assert any(g["name"] == "file q.json" for g in json.loads(p.stdout)["gains"])
    other = _gain_file(tmp_path, "p1.json", "--example", "paper1")
    p = run("montecarlo", "--gain", str(other), "--runs", "2", "--steps", "5")
    assert p.returncode == 2 and p.stdout == "" and len(p.stderr.strip().splitlines()) == 1
    assert "K has shape (1, 4)" in p.stderr and "(4, 8)" in p.stderr
    scaled = _gain_file(tmp_path, "q13.json", "--example", "quadrotor", "--rho", "1.3",
                        "--method", "doubling")
    p = run("montecarlo", "--gain", str(scaled), "--runs", "2", "--steps", "5")
    assert p.returncode == 2 and "rho = 1.3" in p.stderr and "different matrices" not in p.stderr


def test_gain_check_names_each_difference(tmp_path):
    from rrlqr import PolytopicModel, check_gain_for_model, load_gain

    ex = examples.quadrotor()
    g = load_gain(_gain_file(tmp_path, "q.json", "--example", "quadrotor", "--method", "doubling"))
    check_gain_for_model(g, ex.model)  # fits: no error
    slow = PolytopicModel(ex.model.F0, ex.model.G0, ex.model.F, ex.model.G, dt=0.02, name="slow")
    with pytest.raises(ValueError, match=r"dt 0.01 s, the model 0.02 s$"):
        check_gain_for_model(g, slow)
    other = PolytopicModel(ex.model.F0, ex.model.G0, 0.5 * ex.model.F, ex.model.G, dt=0.01, name="mydrone")
    with pytest.raises(ValueError, match=r"does not fit model 'mydrone': different matrices \(model hash"):
        check_gain_for_model(g, other)


def test_a_model_file_without_mu_gets_the_documented_default(tmp_path):
    """One rule with offboard fly (ModelFile.design_settings): mu = 1e10, from Table 1's flat region; printed.
    """
    from rrlqr import DEFAULT_MU

    ex = examples.paper1()
    f = tmp_path / "nomu.json"
    f.write_text(json.dumps({"F0": ex.model.F0.tolist(), "G0": ex.model.G0.tolist(), "F": ex.model.F.tolist(),
                             "G": ex.model.G.tolist(), "Q": np.eye(4).tolist(), "R": [[1.0]]}))
    p = run("design", "--model", str(f), "--format", "json", "--method", "doubling")
    assert p.returncode == 0, p.stderr
    first = p.stderr.splitlines()[0]
    assert "has no 'mu'" in first and "mu = 1e+10 without tuning" in first and "rrlqr tune" in first
    out = json.loads(p.stdout)
    assert out["mu"] == DEFAULT_MU == 1e10 and out["form"] == "closed"
    np.testing.assert_allclose(out["K"], design(ex.model, ex.weights, form="closed", mu=1e10,
                                                method="doubling").K)
    # Table 1's flat region: the margin at the default equals the margin at 1e12
    p = run("margin", "--model", str(f), "--form", "block", "--format", "json", "--rho-max", "2.5")
    assert abs(json.loads(p.stdout)["rho_bar"] - 1.913) < 2e-3
    p = run("design", "--model", str(f), "--mu", "10", "--format", "json")
    assert p.returncode == 0 and "has no 'mu'" not in p.stderr and json.loads(p.stdout)["mu"] == 10.0


def test_exported_gains_carry_their_labels(tmp_path):
    """Item 5: the CSV has a header with the state order; the C header has a guard and a comment block."""
    from rrlqr.vehicles import STATE_LABELS

    gain = _gain_file(tmp_path, "q.json", "--example", "quadrotor", "--method", "doubling")
    data = json.loads(gain.read_text())
    p = run("export", str(gain), "--format", "csv")
    states, inputs, K = _read_csv(p.stdout)
    assert len(states) == 8 and len(inputs) == 4 and states == data["states"]
    # Example 2's state is x = [e_v; e_p] in the vehicle layout: the same quantities in the same order
    assert [s.removeprefix("e_").split("_")[0] for s in states] == ["vx", "vy", "vz", "yaw", "x", "y", "z",
                                                                   "yaw"]
    def unit(name):
        return next(u for u in ("_rad_s", "_m_s", "_rad", "_m") if name.endswith(u))

    assert [unit(s) for s in states] == [unit(s) for s in STATE_LABELS]  # the same units
    np.testing.assert_array_equal(K, np.array(data["K"]))
    header = run("export", str(gain), "--format", "c").stdout
    comment = header[:header.index("*/")]
    for text in ("dt = 0.01 s", data["model_sha256"], "u = K x", *states, *inputs):
        assert text in comment, text
    guard = f"RRLQR_QUADROTOR_GAIN_{gain_digest(K, data['dt'], data['model_sha256'])[:16].upper()}_H"
    assert header.index("*/") < header.index(f"#ifndef {guard}")
    assert f"#define {guard}" in header
    assert header.rstrip().endswith(f"#endif /* {guard} */")
    assert "static const double RRLQR_QUADROTOR_K[RRLQR_QUADROTOR_M][RRLQR_QUADROTOR_N]" in header


def _c_compiler():
    cc = shutil.which("gcc") or shutil.which("cc")
    if cc is None:
        pytest.skip("no C compiler")
    return cc


def _print_gain(prefix):
    """C statements printing PREFIX_K row by row, then PREFIX_DT, one number a line."""
    return (f'for (int i = 0; i < {prefix}_M; i++) {{ for (int j = 0; j < {prefix}_N; j++) {{ '
            f'printf("%.17g\\n", {prefix}_K[i][j]); }} }}\nprintf("%.17g\\n", {prefix}_DT);\n')


def _build(cc, tmp_path, sources):
    """Compile ``sources`` (name: text) with -Wall -Wextra -Werror, link them, run; (compiler, stdout)."""
    for name, text in sources.items():
        (tmp_path / name).write_text(text)
    exe = tmp_path / "prog"
    c = subprocess.run([cc, "-std=c99", "-Wall", "-Wextra", "-Werror", "-o", str(exe),
                        *(str(tmp_path / name) for name in sources)], capture_output=True, text=True)
    if c.returncode != 0:
        return c, ""
    return c, subprocess.run([str(exe)], capture_output=True, text=True, check=True).stdout


def test_the_c_header_compiles_and_holds_the_gain(tmp_path):
    cc = _c_compiler()
    gain = _gain_file(tmp_path, "p.json", "--example", "paper1", "--rho", "1.3")
    p = run("export", str(gain), "--format", "c", "--output", str(tmp_path / "gain.h"))
    assert p.returncode == 0, p.stderr
    c, out = _build(cc, tmp_path, {"main.c": '#include <stdio.h>\n#include "gain.h"\n#include "gain.h"\n'
                                   # twice: the guard must hold
                                   f'int main(void) {{ {_print_gain("RRLQR_PAPER1")} return 0; }}\n'})
    assert c.returncode == 0, c.stderr
    values = [float(v) for v in out.split()]
    data = json.loads(gain.read_text())
    np.testing.assert_array_equal(values[:-1], np.ravel(data["K"]))
    assert values[-1] == data["dt"] == 1.0


def test_c_headers_of_several_gains_compile_and_link_in_one_program(tmp_path):
    """Item 2: names from a prefix, a guard with the gain's hash: two models, and two gains of one name."""
    cc = _c_compiler()
    ex = examples.paper1()
    named = {"Q": ex.weights.Q.tolist(), "R": ex.weights.R.tolist(), "form": "block", "name": "identified"}
    # two models both named 'identified' (the default name of offboard identify), other gains
    model_a = _write_model(tmp_path / "ma.json", ex.model, mu=1e3, **named)
    model_b = _write_model(tmp_path / "mb.json", ex.model.scaled(0.5), mu=1e6, **named)
    gains = {"paper": _gain_file(tmp_path, "paper.json", "--example", "paper1"),
             "quad": _gain_file(tmp_path, "quad.json", "--example", "quadrotor", "--method", "doubling"),
             "id_a": _gain_file(tmp_path, "a.json", "--model", str(model_a)),
             "id_b": _gain_file(tmp_path, "b.json", "--model", str(model_b))}
    data = {k: json.loads(g.read_text()) for k, g in gains.items()}
    assert data["id_a"]["model"] == data["id_b"]["model"] == "identified"
    assert np.abs(np.array(data["id_a"]["K"]) - np.array(data["id_b"]["K"])).max() > 1e-3
    prefixes = {"paper": "RRLQR_PAPER1", "quad": "RRLQR_QUADROTOR", "id_a": "ID_A", "id_b": "ID_B"}
    for key, gain in gains.items():
        extra = ["--prefix", prefixes[key]] if key.startswith("id_") else []  # the others: the default
        p = run("export", str(gain), "--format", "c", "--output", str(tmp_path / f"{key}.h"), *extra)
        assert p.returncode == 0, p.stderr
    includes = "#include <stdio.h>\n" + "".join(f'#include "{k}.h"\n' for k in gains) + '#include "id_a.h"\n'
    c, out = _build(cc, tmp_path, {
        "main.c": includes + "void other(void);\nint main(void) {\n"
        + _print_gain("RRLQR_PAPER1") + _print_gain("ID_A") + "other();\nreturn 0;\n}\n",
        "other.c": includes + "void other(void);\nvoid other(void) {\n"  # a second translation unit
        + _print_gain("RRLQR_QUADROTOR") + _print_gain("ID_B") + "}\n"})
    assert c.returncode == 0, c.stderr
    values = np.array([float(v) for v in out.split()])
    expected = np.concatenate([[*np.ravel(data[k]["K"]), data[k]["dt"]]
                               for k in ("paper", "id_a", "quad", "id_b")])
    np.testing.assert_array_equal(values, expected)
    # with the default prefix, the two 'identified' gains are not silently one: the compiler refuses
    for key in ("id_a", "id_b"):
        p = run("export", str(gains[key]), "--format", "c", "--output", str(tmp_path / f"{key}.h"))
        assert p.returncode == 0, p.stderr
    c, _ = _build(cc, tmp_path, {"both.c": '#include "id_a.h"\n#include "id_b.h"\n'
                                 "int main(void) { return 0; }\n"})
    assert c.returncode != 0 and "RRLQR_IDENTIFIED_" in c.stderr


def test_c_prefix_is_checked_and_applies_to_the_c_format_only(tmp_path):
    gain = _gain_file(tmp_path, "p.json", "--example", "paper1")
    for argv, message in ((["--prefix", "2x"], "--prefix must be a C identifier"),
                          (["--prefix", "A-B"], "--prefix must be a C identifier"),
                          (["--prefix", "AB_"], "not ending in '_'"),
                          (["--prefix", "AB", "--format", "csv"], "--prefix applies to --format c")):
        p = run("export", str(gain), *argv)
        assert p.returncode == 2 and p.stderr.count("\n") == 1 and message in p.stderr, p.stderr
        assert p.stdout == ""
    p = run("design", "--example", "paper1", "--format", "json", "--prefix", "P")
    assert p.returncode == 2 and "--prefix applies to --format c" in p.stderr and p.stdout == ""
    assert c_prefix("my drone-2") == "RRLQR_MY_DRONE_2" and c_prefix("--") == "RRLQR"


def _write_model(path, model, **extra):
    path.write_text(json.dumps({"F0": model.F0.tolist(), "G0": model.G0.tolist(), "F": model.F.tolist(),
                                "G": model.G.tolist(), "dt": model.dt, **extra}))
    return path


def _sign_flip_model(tmp_path):
    """Input gain from -0.5 to 2.5: no single gain stabilizes both vertices (|1 + g K| < 1 for both g)."""
    return tmp_path / "flip.json", {"F0": [[1.0]], "G0": [[1.0]], "F": [[[0.0]], [[0.0]]],
                                    "G": [[[-1.5]], [[1.5]]], "Q": [[1.0]], "R": [[1.0]], "mu": 1.0,
                                    "dt": 0.01}


def test_design_refuses_a_gain_that_does_not_stabilize_the_polytope(tmp_path):
    f, data = _sign_flip_model(tmp_path)
    f.write_text(json.dumps(data))
    p = run("design", "--model", str(f), "--format", "json", "--method", "doubling")
    assert p.returncode == 3 and p.stdout == ""
    lines = p.stderr.strip().splitlines()
    assert len(lines) == 1 and "not Schur stable over the polytope" in lines[0]
    assert "spectral radius" in lines[0] and "at vertex" in lines[0]


def test_margin_at_rho_bar_0_says_the_model_is_not_stabilized_and_exits_3(tmp_path):
    f, data = _sign_flip_model(tmp_path)
    f.write_text(json.dumps(data))
    p = run("margin", "--model", str(f), "--rho-max", "1", "--rho-step", "0.5")
    assert p.returncode == 3 and p.stdout == ""
    assert "rho_bar = 0" in p.stderr and "not stabilized at rho = 1" in p.stderr
    assert len(p.stderr.strip().splitlines()[-1:]) == 1 and "Traceback" not in p.stderr


def test_design_px4_prints_and_records_the_margins(tmp_path, capsys):
    """px4 is what offboard fly flies by default: rrlqr design takes it too, with its layout."""
    from rrlqr import load_gain, stability_margins, vehicles

    v = vehicles.px4()
    gain = tmp_path / "px4.json"
    assert main(["design", "--example", "px4", "--method", "doubling", "--format", "json",
                 "--output", str(gain)]) == 0
    g = load_gain(gain)
    K = design(v.model, v.weights, form=v.form, mu=v.mu, method="doubling").K
    np.testing.assert_allclose(g.K, K)
    assert g.states == v.layout.states and g.margins is not None
    m = stability_margins(v.model, K)
    assert g.margins["gain_margin"] == pytest.approx(m.gain_margin)
    assert g.margins["delay_margin_steps"] == m.delay_margin_steps >= 2
    assert main(["design", "--example", "px4", "--method", "doubling"]) == 0
    out = capsys.readouterr()
    assert f"margins: {m.describe()}" in out.out and out.err == ""
    # export keeps the section; a file without it (an older one) reads all the same
    assert main(["export", str(gain), "--format", "json", "--output", str(tmp_path / "e.json")]) == 0
    assert load_gain(tmp_path / "e.json").margins == g.margins
    old = json.loads(gain.read_text())
    del old["margins"]
    (tmp_path / "old.json").write_text(json.dumps(old))
    assert load_gain(tmp_path / "old.json").margins is None


def test_the_untuned_default_mu_of_a_model_file_is_warned(tmp_path):
    """A vehicle model file without mu: the warning says mu_bar 1e10 is untuned, and the weak feedback."""
    from rrlqr import vehicles

    v = vehicles.px4()
    f = _write_model(tmp_path / "mydrone.json", v.model, Q=np.asarray(v.weights.Q).tolist(),
                     R=np.asarray(v.weights.R).tolist(), states=list(v.layout.states),
                     inputs=list(v.layout.inputs))
    p = run("design", "--model", str(f), "--method", "doubling")
    assert p.returncode == 0, p.stderr
    assert "mu = 1e+10 without tuning" in p.stderr and "rrlqr tune" in p.stderr
    assert "position feedback on vn is 0.00 1/s" in p.stderr and "mu = 1e+10 is large against Q" in p.stderr
    p = run("design", "--model", str(f), "--method", "doubling", "--mu", "0.46")
    assert p.returncode == 0 and p.stderr == ""


def test_tune_writes_a_gain_file_that_fits_and_reproduces(tmp_path):
    from rrlqr import Weights, check_gain_for_model, load_gain, vehicles

    out = tmp_path / "tuned.json"
    p = run("tune", "px4", "--refine", "0", "--samples", "2", "--output", str(out), "--no-progress")
    assert p.returncode == 0, p.stderr
    for text in ("knobs: mu", "worst RMS position error", "margins: spectral radius", "trade-off",
                 "per second", f"gain file written to {out}"):
        assert text in p.stdout, text
    v = vehicles.px4()
    g = load_gain(out)
    check_gain_for_model(g, v.model, source=str(out))
    assert g.margins["gain_margin"] >= 2 and g.margins["delay_margin_steps"] >= 2
    k = g.knobs
    assert k["design"] == "closed" and k["points"] == 6 and g.mu == k["mu"] and g.form == "closed"
    w = Weights(np.array(k["Q"]), np.array(k["R"]), np.eye(8))
    np.testing.assert_allclose(g.K, design(v.model, w, form="closed", mu=g.mu, method="doubling").K)
    p = run("tune", "px4", "--refine", "0", "--samples", "0", "--json", "--no-progress")
    data = json.loads(p.stdout)
    assert p.returncode == 0 and data["evaluated"] == len(data["candidates"]) and data["rate_per_s"] > 0
    best = min(c["criterion_m"] for c in data["candidates"] if c["feasible"])
    assert data["criterion_m"] == pytest.approx(best, rel=1e-5)


def test_tune_exit_codes(tmp_path):
    p = run("tune", "px4", "--refine", "0", "--samples", "0", "--gain-margin", "1000", "--no-progress")
    assert p.returncode == 3 and "meets the requirements" in p.stderr
    assert len(p.stderr.strip().splitlines()) == 1
    p = run("tune", "paper1", "--no-progress")
    assert p.returncode == 2 and "no vehicle layout" in p.stderr
    code = ("import sys; sys.modules['cvxpy'] = None\n"
            "from rrlqr.cli import main\n"
            "sys.exit(main(['tune', 'px4', '--design', 'lmi', '--no-progress']))\n")
    p = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True)
    assert p.returncode == 4 and "'lmi' extra" in p.stderr and len(p.stderr.strip().splitlines()) == 1


def _read_gain_table(lines, m):
    """(state names, input names, K) from the lines of :func:`rrlqr.cli.gain_table`: blocks of a header of
    state names over ``m`` rows ``input: gains``, the columns continued block after block."""
    states, inputs, columns = [], None, []
    for start in range(0, len(lines), m + 1):
        head, rows = lines[start], lines[start + 1:start + 1 + m]
        names = [r.split(":")[0].strip() for r in rows]
        assert inputs is None or names == inputs  # every block names the same rows
        inputs = names
        states += head.split()
        columns.append(np.array([[float(v) for v in r.split(":", 1)[1].split()] for r in rows]))
    return states, inputs, np.hstack(columns)


def test_design_text_names_every_row_and_column_of_K(capsys):
    """The text summary labels K: the states on top, the inputs on the left (what the JSON says)."""
    assert main(["design", "--example", "quadrotor", "--method", "doubling", "--format", "json"]) == 0
    data = json.loads(capsys.readouterr().out)
    assert main(["design", "--example", "quadrotor", "--method", "doubling"]) == 0
    lines = capsys.readouterr().out.splitlines()
    table = lines[lines.index("K (u = K x; one row per input, one column per state):") + 1:]
    states, inputs, K = _read_gain_table(table, 4)
    assert states == data["states"] and inputs == data["inputs"]
    np.testing.assert_allclose(K, data["K"], rtol=1e-5, atol=1e-12)  # printed to 6 significant digits


def test_a_wide_gain_goes_on_in_blocks_under_its_state_names():
    """An identified model has many states (18 here): no line beyond the width, each number under its name."""
    from rrlqr.cli import gain_table

    K = np.random.default_rng(3).normal(size=(4, 18)) * 10.0 ** np.arange(-6, 12)  # columns of all widths
    states = [f"{axis}_lag{i}_m_s" for axis in ("north", "east", "down") for i in range(6)]
    inputs = ["sp_vn", "sp_ve", "sp_vd", "sp_yaw_rate"]
    lines = gain_table(K, states, inputs, width=110)
    assert max(len(line) for line in lines) <= 110 and len(lines) > 5  # more than one block
    got_states, got_inputs, got = _read_gain_table(lines, 4)
    assert got_states == states and got_inputs == inputs
    np.testing.assert_allclose(got, K, rtol=1e-5)
    with pytest.raises(ValueError, match="4x18"):
        gain_table(K, states[:-1], inputs)
