"""Export the two Siamese branches to ONNX and run them with onnxruntime.

Two graphs, so the template is an *input* of the search graph rather than a
constant baked into it (one export serves every target):

* ``template.onnx``: ``z (1, C, E, E) -> zf`` (the backbone);
* ``search.onnx``: ``x (S, C, I, I), zf -> response (S, 1, R, R)`` (the backbone,
  then the cross-correlation head with ``zf`` as the convolution kernel), with a
  scale head also ``scales (S, 2, R, R)`` (:mod:`siamevent.models.scale_head`), and
  ``features (S, K, F, F)``, the search backbone's output, which the online correlation
  filter learns from (``TrackerConfig.online_filter_weight``; exports of older versions
  lack it). onnxruntime runs only what the fetched outputs need.

The batch axis of ``x`` is dynamic, so one export serves 1 or 3 scales. The
event embedding stays outside the graphs: it is a scatter of a variable number
of events, done by the numba fast path (``siamevent.representations``).
:class:`OnnxBranches` speaks the branches protocol of
:class:`siamevent.tracking.siamese_core.SiameseLocator`.
"""

from __future__ import annotations

import io
import json
import os
import warnings
from pathlib import Path

import numpy as np

from siamevent.errors import CheckpointError, TrackingError
from siamevent.io_utils import atomic_path, atomic_write_text

TEMPLATE_FILE = "template.onnx"
SEARCH_FILE = "search.onnx"
MODEL_CONFIG_FILE = "model_config.json"
OPSET = 17


def _graphs(net):
    import torch

    class TemplateBranch(torch.nn.Module):
        def __init__(self):
            super().__init__()
            self.net = net

        def forward(self, z):
            return self.net.template_features(z)

    class SearchBranch(torch.nn.Module):
        def __init__(self):
            super().__init__()
            self.net = net

        def forward(self, x, zf):
            xf = self.net.features(x)
            if self.net.scale_head is None:
                return self.net.correlate(zf, xf), xf
            return self.net.correlate(zf, xf), self.net.scale_maps(zf, xf), xf

    return TemplateBranch().eval(), SearchBranch().eval()


def export_branches(net, model_config) -> tuple[bytes, bytes]:
    """Serialised ``(template, search)`` ONNX models of ``net`` (a ``SiamEventNet``)."""
    import torch

    template_branch, search_branch = _graphs(net.eval())
    channels = int(net.in_channels)
    z = torch.zeros(1, int(net.template_channels), model_config.exemplar_size, model_config.exemplar_size)
    # Trace the search graph with 2 crops: the head's shared-template branch
    # (template batch 1, search batch > 1) is then the one recorded, and it is
    # valid for any number of scales.
    x = torch.zeros(2, channels, model_config.instance_size, model_config.instance_size)
    outputs = ["response"] + (["scales"] if net.scale_head is not None else []) + ["features"]
    template_bytes, search_bytes = io.BytesIO(), io.BytesIO()
    with torch.no_grad(), warnings.catch_warnings():
        # The tracer warns about the head's batch-size test and about the legacy
        # exporter; neither changes the graph recorded for shared-template search.
        warnings.simplefilter("ignore")
        zf = template_branch(z)
        torch.onnx.export(
            template_branch, (z,), template_bytes, dynamo=False, opset_version=OPSET,
            input_names=["z"], output_names=["zf"],
        )
        torch.onnx.export(
            search_branch, (x, zf), search_bytes, dynamo=False, opset_version=OPSET,
            input_names=["x", "zf"], output_names=outputs,
            dynamic_axes={"x": {0: "scales"}, **{name: {0: "scales"} for name in outputs}},
        )
    return template_bytes.getvalue(), search_bytes.getvalue()


def export_onnx(net, model_config, out_dir: str | os.PathLike) -> dict[str, Path]:
    """Write ``template.onnx``, ``search.onnx`` and ``model_config.json`` into ``out_dir``."""
    out_dir = Path(out_dir)
    out_dir.mkdir(parents=True, exist_ok=True)
    template_bytes, search_bytes = export_branches(net, model_config)
    paths = {
        "template": out_dir / TEMPLATE_FILE,
        "search": out_dir / SEARCH_FILE,
        "model_config": out_dir / MODEL_CONFIG_FILE,
    }
    for key, payload in (("template", template_bytes), ("search", search_bytes)):
        with atomic_path(paths[key]) as tmp:
            tmp.write_bytes(payload)
    atomic_write_text(paths["model_config"], json.dumps(model_config.to_dict(), indent=2) + "\n")
    return paths


def export_pretrained(config: str = "fast", weights: str | os.PathLike | None = None,
                      out_dir: str | os.PathLike = "onnx") -> dict[str, Path]:
    """Export the shipped network of preset ``config`` (or the checkpoint ``weights``)."""
    from siamevent.tracking.pretrained import load_pretrained

    net, model_config = load_pretrained(config, weights)
    return export_onnx(net, model_config, out_dir)


def load_export(path: str | os.PathLike, num_threads: int = 0):
    """``(network, ModelConfig, OnnxBranches)`` of a folder :func:`export_onnx` wrote.

    The graphs run the backbone and heads; the network, built from ``model_config.json``,
    serves only for the event embedding, which stays outside the graphs. So an embedding
    with learned weights (EST's kernel) cannot come from the folder and is refused.
    """
    from siamevent.errors import ConfigError
    from siamevent.models import SiamEventNet
    from siamevent.models.config import ModelConfig

    path = Path(path)
    config_path = path / MODEL_CONFIG_FILE
    if not config_path.is_file():
        raise CheckpointError(f"{config_path}: missing; write it with `siamevent export-onnx --out {path}`")
    try:
        model_config = ModelConfig.from_dict(json.loads(config_path.read_text()), where=str(config_path))
    except (ValueError, TypeError, ConfigError) as exc:  # JSONDecodeError and UnicodeDecodeError are ValueErrors
        raise CheckpointError(f"{config_path}: not a model config export-onnx wrote ({exc})") from exc
    net = SiamEventNet(model_config).eval()
    if net.representation is not None and any(True for _ in net.representation.parameters()):
        raise CheckpointError(
            f"{path}: the {model_config.representation!r} embedding has learned weights, which the ONNX graphs "
            "do not hold; track with the checkpoint instead (--weights MODEL.pt --backend onnx)"
        )
    return net, model_config, OnnxBranches.from_dir(path, num_threads)


def _session(model: bytes | Path, num_threads: int):
    import onnxruntime as ort

    options = ort.SessionOptions()
    if num_threads:
        options.intra_op_num_threads = num_threads
        options.inter_op_num_threads = 1
    options.graph_optimization_level = ort.GraphOptimizationLevel.ORT_ENABLE_ALL
    # Idle worker threads spinning between updates would burn the cores that the
    # embedding (numba) and other processes need.
    options.add_session_config_entry("session.intra_op.allow_spinning", "0")
    source = model if isinstance(model, bytes) else str(model)
    try:
        return ort.InferenceSession(source, options, providers=["CPUExecutionProvider"])
    except Exception as exc:  # noqa: BLE001 - onnxruntime raises its own untyped errors
        where = "in-memory model" if isinstance(model, bytes) else str(model)
        raise CheckpointError(f"{where}: onnxruntime cannot load the graph: {exc}") from exc


class OnnxBranches:
    """The template and search graphs in onnxruntime (branches protocol of ``SiameseLocator``)."""

    def __init__(self, template_model: bytes | Path, search_model: bytes | Path, num_threads: int = 0):
        self._template = _session(template_model, num_threads)
        self._search = _session(search_model, num_threads)
        outputs = {output.name for output in self._search.get_outputs()}
        #: the search graph also gives the scale head's maps (an export of a network with one)
        self.has_scale_head = "scales" in outputs
        #: the search graph also gives the search features (older exports do not)
        self.has_features = "features" in outputs

    @classmethod
    def from_network(cls, net, model_config, num_threads: int = 0) -> "OnnxBranches":
        """Export ``net`` in memory and load it (nothing is written to disk)."""
        template_bytes, search_bytes = export_branches(net, model_config)
        return cls(template_bytes, search_bytes, num_threads)

    @classmethod
    def from_dir(cls, path: str | os.PathLike, num_threads: int = 0) -> "OnnxBranches":
        """Load the graphs ``export_onnx`` wrote into ``path``."""
        path = Path(path)
        for name in (TEMPLATE_FILE, SEARCH_FILE):
            if not (path / name).is_file():
                raise CheckpointError(
                    f"{path / name}: missing; write it with `siamevent export-onnx --out {path}`"
                )
        return cls(path / TEMPLATE_FILE, path / SEARCH_FILE, num_threads)

    def template(self, z: np.ndarray) -> np.ndarray:
        return self._template.run(None, {"z": np.ascontiguousarray(z, dtype=np.float32)})[0]

    def responses(self, template_features: np.ndarray, x: np.ndarray) -> np.ndarray:
        return self._run(template_features, x, with_scales=False)[0]

    def responses_and_scales(self, template_features: np.ndarray, x: np.ndarray):
        """``(S, R, R)`` responses and the scale head's ``(S, 2, R, R)`` maps (None without a head)."""
        return self._run(template_features, x, with_scales=self.has_scale_head)

    def responses_scales_and_features(self, template_features: np.ndarray, x: np.ndarray, with_scales: bool):
        """As :meth:`responses_and_scales`, and the ``(S, K, F, F)`` search features."""
        if not self.has_features:
            raise TrackingError("this search.onnx has no 'features' output, which the online filter "
                                "(online_filter_weight) needs: export it again with `siamevent export-onnx`, "
                                "or use --tracker-set online_filter_weight=0")
        return self._run(template_features, x, with_scales=with_scales and self.has_scale_head, with_features=True)

    def _run(self, template_features: np.ndarray, x: np.ndarray, with_scales: bool, with_features: bool = False):
        # fetching the response alone leaves the scale head's nodes unrun
        feeds = {"x": np.ascontiguousarray(x, dtype=np.float32), "zf": template_features}
        names = ["response"] + (["scales"] if with_scales else []) + (["features"] if with_features else [])
        outputs = self._search.run(names, feeds)
        scales = outputs[1] if with_scales else None
        if with_features:
            return outputs[0][:, 0], scales, outputs[-1]
        return outputs[0][:, 0], scales
