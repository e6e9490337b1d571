"""`aerofdc export`: a model file as an ONNX graph carrying its metadata, `detect` on the graph
giving the torch net's answers, the int8 copy calibrated on training windows, and bad input."""

import json

import numpy as np
import onnx
import pandas as pd
import pytest
from test_detect import flight_table

from aerofdc.cli import main
from aerofdc.logs.flightlog import write_log
from aerofdc.nets.model import build_vgg16_fdc
from aerofdc.nets.modelfile import ModelMeta, save_model_file

PROBS = [f"p{c}" for c in range(10)]


@pytest.fixture(scope="module")
def small_model(tmp_path_factory) -> tuple:
    folder = tmp_path_factory.mktemp("export")
    model = folder / "small.pt"
    meta = ModelMeta("all_tile", 32, 0.449, 0.226, persistence={"k": 2, "n": 3, "threshold": 0.8})
    save_model_file(model, build_vgg16_fdc(width=0.0625), meta)
    log = write_log(flight_table(240, 10, 4), folder / "flight.csv")
    return model, meta, log


def test_the_graph_carries_the_metadata_and_detect_gives_the_torch_answers(
    small_model, tmp_path, capsys
):
    model, meta, log = small_model
    assert main(["export", str(model), "--out", str(tmp_path / "onnx")]) == 0
    graph = tmp_path / "onnx" / "model.onnx"
    stored = {p.key: p.value for p in onnx.load(str(graph)).metadata_props}
    assert json.loads(stored["aerofdc"]) == json.loads(json.dumps(meta.to_dict()))
    assert not (tmp_path / "onnx" / "model.int8.onnx").exists()
    answers = {}
    for name, path in (("torch", model), ("onnx", graph)):
        out = tmp_path / f"{name}.csv"
        assert main(["detect", str(log), "--model", str(path), "--out", str(out)]) == 0
        answers[name] = pd.read_csv(out)
    torch_answers, onnx_answers = answers["torch"], answers["onnx"]
    assert (torch_answers.case == onnx_answers.case).all()
    assert (torch_answers.declared == onnx_answers.declared).all()
    assert np.allclose(torch_answers[PROBS], onnx_answers[PROBS], atol=1e-4)
    assert "model.onnx" in capsys.readouterr().out


def _no_metadata(small_model, tmp_path):
    main(["export", str(small_model[0]), "--out", str(tmp_path / "plain")])
    graph = onnx.load(str(tmp_path / "plain" / "model.onnx"))
    del graph.metadata_props[:]
    onnx.save(graph, str(tmp_path / "foreign.onnx"))
    return tmp_path / "foreign.onnx"


@pytest.mark.parametrize(
    ("case", "culprit"),
    [
        ("int8 without a fold", "--int8: the model file names no training fold"),
        ("a graph without aerofdc's metadata", "foreign.onnx: an ONNX graph without aerofdc's"),
        ("a text file named .onnx", "text.onnx: not a readable ONNX graph"),
        ("a missing graph", "missing.onnx: ONNX file not found"),
    ],
)
def test_bad_input_is_one_line_and_exit_2(small_model, tmp_path, capsys, case, culprit):
    model, _, log = small_model
    if case == "int8 without a fold":
        args = ["export", str(model), "--out", str(tmp_path / "out"), "--int8"]
    else:
        graph = tmp_path / "missing.onnx"
        if case == "a graph without aerofdc's metadata":
            graph = _no_metadata(small_model, tmp_path)
        elif case == "a text file named .onnx":
            graph = tmp_path / "text.onnx"
            graph.write_text("not a graph\n")
        args = ["detect", str(log), "--model", str(graph), "--out", str(tmp_path / "out.csv")]
    capsys.readouterr()
    assert main(args) == 2
    err = capsys.readouterr().err
    assert culprit in err and len(err.strip().splitlines()) == 1
    assert not (tmp_path / "out").exists() and not (tmp_path / "out.csv").exists()


def test_int8_is_calibrated_on_the_models_training_windows(evaluated, tmp_path, capsys):
    model = json.loads((evaluated / "reports/best_model.json").read_text())["pruned"]
    out = tmp_path / "onnx"
    args = ["export", str(evaluated / model), "--out", str(out), "--int8"]
    assert main([*args, "--data", str(evaluated / "data")]) == 0
    printed = capsys.readouterr().out
    agreement = float(printed.split("on ")[-1].split("%")[0])
    assert agreement >= 80.0 and "training windows of random fold 0" in printed
    int8 = out / "model.int8.onnx"
    stored = {p.key: p.value for p in onnx.load(str(int8)).metadata_props}
    assert json.loads(stored["aerofdc"])["fold"] == 0
    assert int8.stat().st_size < (out / "model.onnx").stat().st_size
    log = write_log(flight_table(120, 10, 5), tmp_path / "flight.csv")
    assert main(["detect", str(log), "--model", str(int8), "--out", str(tmp_path / "p.csv")]) == 0
    assert len(pd.read_csv(tmp_path / "p.csv")) == 91


def test_the_int8_copy_keeps_the_convs_under_16_channels_in_fp32(tmp_path):
    # 1/8 width: convs of 8, 8, 16, 16, 32, ... channels; ONNX Runtime's int8 convs lose to its
    # fp32 ones below 16 (aerofdc.deploy.onnxfile.INT8_MIN_CHANNELS)
    import torch

    from aerofdc.deploy.onnxfile import narrow_convs, quantise
    from aerofdc.nets.onnxgraph import to_onnx

    torch.manual_seed(0)
    net = build_vgg16_fdc(width=0.125).eval()
    raw = to_onnx(net, torch.zeros(2, 1, 32, 32), tmp_path)
    convs = [n.name for n in onnx.load(str(raw)).graph.node if n.op_type == "Conv"]
    assert narrow_convs(raw) == convs[:2]
    images = np.random.default_rng(0).random((8, 1, 32, 32), dtype=np.float32)
    nodes = onnx.load(str(quantise(raw, tmp_path, images))).graph.node
    # a quantised conv reads its weight through a DequantizeLinear; the narrow ones read floats
    made = {o: n.op_type for n in nodes for o in n.output}
    weight_source = [made.get(n.input[1], "initializer") for n in nodes if n.op_type == "Conv"]
    assert weight_source == ["initializer"] * 2 + ["DequantizeLinear"] * (len(convs) - 2)
