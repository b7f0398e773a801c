"""``pfmap predict --memory`` and ``pfmap evaluate --memory``: the memory changes pfmap_plus's
predictions only where it is given and weighted; the input's own tracks never enter it; bad
memory input is one line on stderr and status 2."""
from __future__ import annotations

import numpy as np
import pandas as pd
import pytest

from pfmap_jax.cli import main
from pfmap_jax.data.readers import data_root, read_trajectories

GOAL = ["--set", "memory_goal_w=0.25"]


def write(df, path):
    path.write_text("".join(f"{int(r.frame)} {r.agent_id:g} {r.x:.4f} {r.y:.4f}\n" for r in df.itertuples()))
    return path


@pytest.fixture(scope="module")
def files(tmp_path_factory):
    d = tmp_path_factory.mktemp("memory")
    z2 = read_trajectories(data_root() / "all" / "crowds_zara02.txt")
    write(z2[z2.frame < z2.frame.min() + 800], d / "input.txt")  # 80 steps of zara02
    z3 = read_trajectories(data_root() / "train" / "crowds_zara03_train.txt")
    write(z3, d / "memory.txt")
    far = z3.assign(x=z3.x + 1000.0)
    write(far, d / "far.txt")
    # every 3rd sample of each track: at the default 2.5 fps its people walk 3x too fast
    write(z3[(z3.frame // 10) % 3 == 0], d / "slow_rate.txt")
    (d / "empty.txt").write_text("")
    return d


def run(argv, capsys):
    with pytest.raises(SystemExit) as info:
        main(argv)
    return info.value.code, capsys.readouterr().err


def predict(files, name, extra, capsys):
    out = files / f"{name}.csv"
    code, err = run(["predict", "--input", str(files / "input.txt"), "--method", "pfmap_plus", "--out", str(out)]
                    + extra, capsys)
    assert code == 0, err
    return pd.read_csv(out), err


def test_memory_moves_pfmap_plus_and_the_input_itself_is_left_out(files, capsys):
    plain, _ = predict(files, "plain", GOAL, capsys)
    with_mem, err = predict(files, "mem", GOAL + ["--memory", str(files / "memory.txt")], capsys)
    assert "memory file" in err and "points" in err and "covers" in err
    assert (with_mem[["x", "y"]] - plain[["x", "y"]]).abs().to_numpy().max() > 0.05
    # the input's own tracks as memory: excluded with a note, so exactly the model without memory
    own, err = predict(files, "own", GOAL + ["--memory", str(files / "input.txt")], capsys)
    assert "input's own tracks" in err and "without scene memory" in err
    pd.testing.assert_frame_equal(own, plain)
    # a second file next to the input's own: the other file's memory alone
    both, _ = predict(files, "both", GOAL + ["--memory", str(files / "input.txt"), "--memory",
                                             str(files / "memory.txt")], capsys)
    pd.testing.assert_frame_equal(both, with_mem)
    # the memory's own rate: every 3rd sample at 2.5/3 fps is the same site again
    slow, err = predict(files, "slow", GOAL + ["--memory", str(files / "slow_rate.txt"), "--memory-fps", "0.833333"],
                        capsys)
    assert (slow[["x", "y"]] - plain[["x", "y"]]).abs().to_numpy().max() > 0.05


def test_without_weights_the_memory_checks_itself(files, capsys):
    """No --set memory_*: the memory's last 20% is predicted from the rest with each validated
    row; the winner is said on stderr and used (zara03's memory helps zara02: not all 0)."""
    plain, _ = predict(files, "plain0", [], capsys)
    checked, err = predict(files, "checked", ["--memory", str(files / "memory.txt")], capsys)
    line = next(ln for ln in err.splitlines() if "self-check" in ln)
    assert "windows of the memory's last 20%" in line and "memory_goal_w=0.3" in line, line
    assert (checked[["x", "y"]] - plain[["x", "y"]]).abs().to_numpy().max() > 0.05


@pytest.mark.parametrize("case,extra,named", [
    ("missing", ["--memory", "{d}/none.txt"], ("none.txt",)),
    ("empty", ["--memory", "{d}/empty.txt"], ("empty.txt",)),
    ("far", ["--memory", "{d}/far.txt"], ("covers none",)),
    ("rate", ["--memory", "{d}/slow_rate.txt"], ("--memory-fps",)),
    ("method", ["--memory", "{d}/memory.txt", "--method", "cvm"], ("only pfmap_plus",)),
    ("fps", ["--memory", "{d}/memory.txt", "--memory-fps", "-1"], ("--memory-fps must",)),
    ("fps_text", ["--memory", "{d}/memory.txt", "--memory-fps", "abc"], ("--memory-fps must", "'abc'")),
])
def test_bad_memory_is_one_line_and_status_2(files, capsys, case, extra, named):
    argv = ["predict", "--input", str(files / "input.txt"), "--method", "pfmap_plus", "--out", str(files / "x.csv")]
    code, err = run(argv + [a.format(d=files) for a in extra], capsys)
    lines = [ln for ln in err.splitlines() if ln.strip()]
    assert code == 2 and "Traceback" not in err, err
    assert len(lines) == 1 and lines[0].startswith("error: "), err
    for word in named:
        assert word in lines[0], (word, lines[0])


@pytest.mark.slow
def test_evaluate_memory_auto_names_its_files_and_none_is_the_default(tmp_path, capsys):
    base = ["evaluate", "--scenes", "zara1", "--methods", "pfmap_plus", "--quiet"] + GOAL
    code, err = run(base + ["--out", str(tmp_path / "none")], capsys)
    assert code == 0, err
    code, err_none = run(base + ["--memory", "none", "--out", str(tmp_path / "none2")], capsys)
    code, err = run(base + ["--memory", "auto", "--out", str(tmp_path / "auto")], capsys)
    assert code == 0, err
    assert "crowds_zara02_train.txt (" in err and "crowds_zara03_train.txt (" in err and "points" in err
    a, n, n2 = (pd.read_csv(tmp_path / x / "metrics.csv") for x in ("auto", "none", "none2"))
    cols = ["ade", "fde"]
    np.testing.assert_array_equal(n[cols].to_numpy(), n2[cols].to_numpy())
    assert float(a.fde.iloc[0]) < float(n.fde.iloc[0]) - 0.01
    code, err = run(base + ["--memory", "auto", "--scenes", "eth", "--out", str(tmp_path / "eth")], capsys)
    assert code == 0 and "no memory" in err
