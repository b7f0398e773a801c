"""What the commands print for a newcomer: bare ``pfmap``, the defaults of ``methods --options``,
and a repo that stands alone (``evaluate``'s sampled tables: tests/harness/test_scoring.py)."""
from __future__ import annotations

import re
from pathlib import Path

import pytest

from pfmap_jax.cli import main
from pfmap_jax.methods.pfmap import MAP_SAMPLER
from pfmap_jax.methods.plus import CONTINUOUS, PLUS_LOSO


def _run(argv, capsys):
    with pytest.raises(SystemExit) as code:
        main(argv)
    out = capsys.readouterr()
    return code.value.code, out.out, out.err


def test_bare_pfmap_prints_the_usage_and_help_laid_out(capsys):
    """click's convention for a group called without a command: the help on stderr, status 2
    (``--help``: on stdout, status 0), laid out on its lines, not squashed into one error line."""
    code, out, err = _run([], capsys)
    lines = err.splitlines()
    assert code == 2 and out == "" and lines[0] == "Usage: pfmap [OPTIONS] COMMAND [ARGS]..."
    assert "Commands:" in lines and any(ln.split()[:1] == ["evaluate"] for ln in lines) and len(lines) > 10
    assert not err.startswith("error:")
    code, out, err = _run(["--help"], capsys)
    assert code == 0 and out.splitlines()[0] == lines[0]


def test_methods_options_say_the_value_used_not_unset(capsys):
    code, out, _ = _run(["methods", "--options"], capsys)
    assert code == 0 and "default unset" not in out
    lines = out.splitlines()

    def default_of(key):
        return lines[lines.index(next(ln for ln in lines if ln.split()[:1] == [key])) + 1]

    for key in CONTINUOUS:
        text = default_of(key)
        assert "leave-one-scene-out table" in text, key
        plus = text.split("pfmap_plus: ")[1].split("; ")[0]
        for scene, row in PLUS_LOSO.items():  # each scene's value is said beside its name (or is everyone's)
            group = next((g for g in plus.split("), ") if scene in g), plus)
            assert group.startswith(f"{row[key]:g} (" if scene in group else f"{row[key]:g} on every scene"), (
                key, scene, text)
    assert "pfmap: 0.33 (eth)" in default_of("sigma_heading") and MAP_SAMPLER["pfmap"]["eth"][2] == 0.33
    assert "0.005 (univ)" in default_of("decel")
    assert default_of("workers").split()[:3] == ["default", "every", "CPU;"]


def test_the_repo_stands_alone_and_the_readme_says_what_the_default_run_leaves_out():
    """A clone has none of the project's shared folder: nothing in the repo points there; the
    README's links resolve inside the repo (the method's reading is docs/method.md); it says the
    default test run deselects the slow tests and how to run them."""
    root = Path(__file__).resolve().parents[2]
    skip = {".git", ".venv", "__pycache__", ".pytest_cache"}
    for path in root.rglob("*"):
        if path.is_file() and not skip & set(path.relative_to(root).parts) and path.suffix in {
                ".py", ".md", ".toml", ".txt", ".json", ".cfg", ".ini", ".csv"} and "egg-info" not in str(path):
            if path.stat().st_size < 5_000_000:
                text = path.read_text(errors="replace")
                assert ".." + "/shared" not in text and "/work" + "/shared" not in text, path
    readme = (root / "README.md").read_text()
    links = re.findall(r"\]\(([^)#:]+)\)", readme)
    assert "docs/method.md" in links and all((root / link).is_file() for link in links), links
    method = (root / "docs" / "method.md").read_text()
    assert all(f"## {n}." in method for n in range(1, 8))  # the sections the docstrings cite (s.2, s.5)
    assert "deselects" in readme and "python -m pytest -m slow" in readme


def test_predict_gives_a_part_of_a_bundled_file_its_map_and_none_turns_it_off(tmp_path, capsys):
    """A part of biwi_hotel.txt (frames 7000-7300, where the map bends agent 150's path) gets
    hotel's obstacle map, said on stderr, the same file as with the map given; ``--obstacles
    none`` reads no map and predicts another path."""
    from pfmap_jax.data.readers import data_root, read_trajectories

    df = read_trajectories(data_root() / "all" / "biwi_hotel.txt")
    part = tmp_path / "part.txt"
    df[df.frame.between(7000, 7300)].to_csv(part, sep=" ", header=False, index=False, float_format="%.17g")
    runs = {}
    for name, extra in (("auto", []), ("given", ["--obstacles", str(data_root() / "obstacles" / "biwi_hotel.map.xml")]),
                        ("none", ["--obstacles", "none"])):
        code, _, err = _run(["--no-cache", "predict", "--input", str(part), "--method", "pfmap_plus",
                             "--out", str(tmp_path / f"{name}.csv"), *extra], capsys)
        assert code in (0, None), err
        runs[name] = ((tmp_path / f"{name}.csv").read_text(), err)
    assert "obstacle map biwi_hotel.map.xml" in runs["auto"][1]
    assert "obstacle map" not in runs["given"][1] + runs["none"][1]
    assert runs["auto"][0] == runs["given"][0] != runs["none"][0]
