"""No traceback from any command-line input: every subcommand, given a bad value, exits with
status 2 and one line on stderr that names what is wrong: the option (or file, or --set key) and
the value given. Tiny inputs; almost every case fails before a model is built."""
from __future__ import annotations

import pytest

from pfmap_jax.cli import main

GOOD = "0 1 0.0 0.0\n10 1 0.4 0.0\n20 1 0.8 0.0\n"


@pytest.fixture(scope="module")
def files(tmp_path_factory):
    d = tmp_path_factory.mktemp("cli")
    (d / "good.txt").write_text(GOOD)
    (d / "empty.txt").write_text("")
    (d / "nan.txt").write_text("0 1 0.0 nan\n")
    (d / "text.txt").write_text("0 1 2.0 3.0\n10 1 abc 3.0\n")
    (d / "three.txt").write_text("0 1 0.0\n")
    (d / "pred.csv").write_text("agent_id,start_frame,frame,step,x,y\n1,0,30,1,1.2,0.0\n")
    (d / "pred_bad.csv").write_text("agent_id,start_frame,frame,step,x,y\n1,0,30,1,abc,0.0\n")
    (d / "bad.json").write_text("{not json")
    return d


def _cases(d):
    good, empty, pred = d / "good.txt", d / "empty.txt", d / "pred.csv"
    out = d / "o.csv"
    p = ["predict", "--input", str(good), "--out", str(out)]
    s = ["score", "--pred", str(pred), "--truth", str(good)]
    return {
        # the group
        "unknown_command": (["bogus"], ("'bogus'",)),
        "unknown_flag": (["--bogus", "methods"], ("'--bogus'",)),
        # methods
        "methods_flag": (["methods", "--verbose"], ("'--verbose'",)),
        # evaluate
        "eval_scene": (["evaluate", "--scenes", "hotell"], ('hotell',)),
        "eval_method": (["evaluate", "--methods", "cvm,pfmapp"], ('pfmapp',)),
        "eval_horizon": (["evaluate", "--horizon", "9"], ("'--horizon'", "'9'")),
        "eval_protocol": (["evaluate", "--protocol", "sgann"], ("'--protocol'", "'sgann'")),
        "eval_typo_key": (["evaluate", "--methods", "pfmap", "--set", "terms_of=linearity"], ('--set terms_of',)),
        "eval_text_number": (["evaluate", "--methods", "pfmap", "--set", "n_candidates=abc"],
            ('--set n_candidates=abc',)),
        "eval_zero": (["evaluate", "--methods", "pfmap", "--set", "n_candidates=0"], ('--set n_candidates=0',)),
        "eval_negative": (["evaluate", "--methods", "simk", "--set", "eps=-1"], ('--set eps=-1',)),
        "eval_unused_key": (["evaluate", "--methods", "cvm,linear", "--set", "k=5"], ('--set k',)),
        "eval_no_equals": (["evaluate", "--set", "n_candidates"], ('--set', "'n_candidates'")),
        "eval_bad_term": (["evaluate", "--methods", "pfmap", "--set", "terms_off=speeed"],
            ('--set terms_off=speeed', 'speeed')),
        "eval_params_missing": (["evaluate", "--methods", "pfmap", "--params", str(d / "none.json")], ('none.json',)),
        # predict
        "predict_missing": (["predict", "--input", str(d / "none.txt"), "--out", str(out)], ('none.txt',)),
        "predict_empty": (["predict", "--input", str(empty), "--out", str(out)], ('empty.txt',)),
        "predict_nan": (["predict", "--input", str(d / "nan.txt"), "--out", str(out)], ('nan.txt:1', 'column y')),
        "predict_text": (["predict", "--input", str(d / "text.txt"), "--out", str(out)], ('text.txt:2', "'abc'")),
        "predict_fields": (["predict", "--input", str(d / "three.txt"), "--out", str(out)], ('three.txt:1', 'got 3')),
        "predict_fps_text": (p + ["--fps", "fast"], ('--fps must', "'fast'")),
        "predict_fps_zero": (p + ["--fps", "0"], ('--fps must', "'0'")),
        "predict_fps_negative": (p + ["--fps", "-2.5"], ('--fps must', "'-2.5'")),
        "predict_fps_nan": (p + ["--fps", "nan"], ('--fps must', "'nan'")),
        "predict_frame_step": (p + ["--frame-step", "0"], ('--frame-step must', "'0'")),
        "predict_frame_step_text": (p + ["--frame-step", "ten"], ('--frame-step must', "'ten'")),
        "predict_frame_step_divides": (p + ["--frame-step", "3"], ('frame step 3',)),
        "predict_format": (p + ["--format", "xml"], ("'--format'", "'xml'")),
        "predict_method": (p + ["--method", "cvmm"], ("'cvmm'",)),
        "predict_typo_key": (p + ["--method", "pfmap", "--set", "n_candidate=3"], ('--set n_candidate',)),
        "predict_text_number": (p + ["--method", "pfmap", "--set", "n_candidates=abc"], ('--set n_candidates=abc',)),
        "predict_unused_key": (p + ["--set", "k=3"], ('--set k',)),
        "predict_horizon": (p + ["--horizon", "0"], ("'--horizon'",)),
        "predict_horizon_text": (p + ["--horizon", "twelve"], ("'--horizon'", "'twelve'")),
        "predict_chunk": (p + ["--chunk", "0"], ("'--chunk'",)),
        "predict_obstacles": (p + ["--obstacles", str(d / "none.xml")], ('none.xml',)),
        "predict_no_input": (["predict", "--out", str(out)], ("'--input'",)),
        # score
        "score_missing_pred": (["score", "--pred", str(d / "none.csv"), "--truth", str(good)], ('none.csv',)),
        "score_bad_pred": (["score", "--pred", str(d / "pred_bad.csv"), "--truth", str(good)],
            ('pred_bad.csv:2', "'abc'")),
        "score_empty_truth": (["score", "--pred", str(pred), "--truth", str(empty)], ('empty.txt',)),
        "score_fps": (s + ["--fps", "-1"], ('--fps must', "'-1'")),
        "score_horizon": (s + ["--horizon", "12"], ('--horizon is 12',)),
        "score_horizon_zero": (s + ["--horizon", "0"], ("'--horizon'",)),
        "score_protocol": (s + ["--protocol", "all"], ("'--protocol'", "'all'")),
        # show
        "show_scene": (["show", "--scene", "hotell", "--sample", "0", "--out", str(d / "s.png")],
            ("'--scene'", "'hotell'")),
        "show_sample_text": (["show", "--scene", "hotel", "--sample", "first", "--out", str(d / "s.png")],
            ("'--sample'", "'first'")),
        "show_sample_negative": (["show", "--scene", "hotel", "--sample", "-1", "--out", str(d / "s.png")],
            ("'--sample'", '-1')),
        "show_baselines": (["show", "--scene", "hotel", "--sample", "0", "--baselines", "cvmm", "--out", str(d / "s.png")],
            ("'--baselines'", 'cvmm')),
        # tune
        "tune_scene": (["tune", "--scene", "hotell"], ("'--scene'", "'hotell'")),
        "tune_steps": (["tune", "--scene", "hotel", "--steps", "0"], ("'--steps'",)),
        "tune_lr_text": (["tune", "--scene", "hotel", "--lr", "fast"], ("'--lr'", "'fast'")),
        "tune_lr_negative": (["tune", "--scene", "hotel", "--lr", "-0.1"], ('lr must', '-0.1')),
        "tune_tau_zero": (["tune", "--scene", "hotel", "--tau", "0"], ('tau must', '0.0')),
        "tune_batch": (["tune", "--scene", "hotel", "--batch-size", "-4"], ("'--batch-size'",)),
        # bench
        "bench_batch": (["bench", "--batch", "0"], ("'--batch'",)),
        "bench_batch_text": (["bench", "--batch", "many"], ("'--batch'", "'many'")),
        "bench_scene": (["bench", "--scene", "mall"], ("'--scene'", "'mall'")),
        "bench_repeats": (["bench", "--repeats", "0"], ("'--repeats'",)),
        "bench_workers": (["bench", "--workers", "-1"], ("'--workers'",)),
    }


CASES = sorted(_cases(__import__("pathlib").Path("/x")))


@pytest.mark.parametrize("case", CASES)
def test_bad_input_is_one_line_and_status_2(case, files, capsys):
    argv, named = _cases(files)[case]
    with pytest.raises(SystemExit) as info:
        main(argv)
    err = capsys.readouterr().err
    assert info.value.code == 2, err
    assert "Traceback" not in err
    lines = [ln for ln in err.splitlines() if ln.strip()]
    assert len(lines) == 1 and lines[0].startswith("error: "), err
    for word in named:  # the option (or file, or key) at fault, and the value given to it
        assert word in lines[0], (word, lines[0])


def test_good_input_still_works(files, capsys):
    with pytest.raises(SystemExit) as info:
        main(["predict", "--input", str(files / "good.txt"), "--out", str(files / "ok.csv")])
    assert info.value.code == 0
    assert (files / "ok.csv").read_text().splitlines()[0] == "agent_id,start_frame,frame,step,x,y"
