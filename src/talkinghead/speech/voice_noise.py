"""The piper voice's noise, drawn from a seed of the phrase it speaks: the same text sounds the same.

A VITS voice draws Gaussian noise twice per phrase (``RandomNormalLike`` nodes: for the stochastic
phoneme durations and for the latent frames the waveform is decoded from). onnxruntime's generator
goes on from call to call of a session, so a phrase sounded one way or another depending on what the
process had spoken before: a server gave the same request a different voice, and adding a take to the
built-in speaker's session changed how every later take sounded (and so the whole database).

:func:`seed_noise` turns each such node into a graph input (``noise_0``, ``noise_1``, …) holding a flat
buffer of standard normal numbers; the graph reshapes the first ``prod(shape)`` of them to the shape
the node would have drawn (tiling the buffer if it is ever too short, so no phrase fails).
:class:`SeededSession` wraps the onnxruntime session and feeds those inputs from a generator seeded by
a digest of the phrase's own inputs (phoneme ids and scales): one phrase, one sound, whatever came
before, in any process.
"""

from __future__ import annotations

import hashlib
from collections.abc import Mapping, Sequence
from typing import Any

import numpy as np

NOISE_INPUT = "noise_"
"""Prefix of the graph inputs that replace the voice's random nodes, numbered in graph order."""
PHONEME_INPUT = "input"
"""piper's VITS input of phoneme ids, ``(1, T)``: the noise buffers are sized from its length."""
FRAMES_PER_ID = 8
"""Latent frames per phoneme id the buffers hold: piper puts a pad id between phonemes, so ids average
about 3 frames each; a longer phrase's noise repeats its buffer (it does not fail)."""
CHANNELS = 192
"""Latent channels of piper's medium and high voices: the largest noise a frame needs."""


def _node(op: str, inputs: Sequence[str], output: str, **attrs: Any) -> Any:
    # heavy: the ONNX protobuf library, needed only to patch a voice graph
    import onnx

    return onnx.helper.make_node(op, list(inputs), [output], name=output, **attrs)


def _replacement(node: Any, source: str) -> list[Any]:
    """Nodes giving ``node``'s output from the flat buffer input ``source``: its first
    ``prod(shape(x))`` numbers (the buffer tiled as often as needed) reshaped to ``shape(x)``."""
    # heavy: the ONNX protobuf library, needed only to patch a voice graph
    import onnx

    x, out, p = node.input[0], node.output[0], f"{source}/"
    one = onnx.helper.make_tensor(f"{p}one", onnx.TensorProto.INT64, [1], [1])
    zero = onnx.helper.make_tensor(f"{p}zero", onnx.TensorProto.INT64, [1], [0])
    return [
        _node("Constant", [], f"{p}one", value=one),
        _node("Constant", [], f"{p}zero", value=zero),
        _node("Shape", [x], f"{p}shape"),
        _node("ReduceProd", [f"{p}shape"], f"{p}count", keepdims=1),
        _node("Shape", [source], f"{p}have"),
        _node("Add", [f"{p}count", f"{p}have"], f"{p}sum"),
        _node("Sub", [f"{p}sum", f"{p}one"], f"{p}ceil"),
        _node("Div", [f"{p}ceil", f"{p}have"], f"{p}repeats"),
        _node("Tile", [source, f"{p}repeats"], f"{p}tiled"),
        _node("Slice", [f"{p}tiled", f"{p}zero", f"{p}count"], f"{p}flat"),
        _node("Reshape", [f"{p}flat", f"{p}shape"], out),
    ]


def seed_noise(graph: Any) -> int:
    """Replace every ``RandomNormalLike`` node of the ONNX ``graph`` (standard normal, float) by a
    flat float input ``noise_K``; returns how many were replaced. Other random nodes are refused."""
    # heavy: the ONNX protobuf library, needed only to patch a voice graph
    import onnx

    g = graph.graph
    nodes, count = [], 0
    for node in g.node:
        if node.op_type != "RandomNormalLike":
            if node.op_type.startswith("Random"):
                raise ValueError(
                    f"voice graph: {node.op_type} node {node.name!r} cannot be seeded per phrase"
                )
            nodes.append(node)
            continue
        attrs = {a.name: onnx.helper.get_attribute_value(a) for a in node.attribute}
        if attrs.get("mean", 0.0) != 0.0 or attrs.get("scale", 1.0) != 1.0 or attrs.get("dtype", 1) != 1:
            raise ValueError(f"voice graph: {node.name!r} is not a standard normal float draw")
        source = f"{NOISE_INPUT}{count}"
        g.input.append(onnx.helper.make_tensor_value_info(source, onnx.TensorProto.FLOAT, ["noise"]))
        nodes.extend(_replacement(node, source))
        count += 1
    del g.node[:]
    g.node.extend(nodes)
    return count


def phrase_seed(feeds: Mapping[str, np.ndarray], seed: int) -> int:
    """A 64-bit seed digesting ``seed`` and every input of one call (name, type, shape and values)."""
    h = hashlib.sha256(str(seed).encode())
    for name in sorted(feeds):
        a = np.ascontiguousarray(feeds[name])
        h.update(f"{name}:{a.dtype.str}:{a.shape}".encode())
        h.update(a.tobytes())
    return int.from_bytes(h.digest()[:8], "little")


class SeededSession:
    """An onnxruntime session of a voice patched by :func:`seed_noise` that feeds its noise inputs
    from the phrase's own seed (:func:`phrase_seed`); everything else is the session's."""

    def __init__(self, session: Any, seed: int) -> None:
        self._session = session
        self._seed = seed
        self._noise = [i.name for i in session.get_inputs() if i.name.startswith(NOISE_INPUT)]

    def run(
        self, output_names: Sequence[str] | None, feeds: Mapping[str, Any], run_options: Any = None
    ) -> Any:
        """``session.run`` with the noise buffers added to ``feeds``."""
        feeds = dict(feeds)
        if self._noise:
            ids = np.asarray(feeds[PHONEME_INPUT])
            size = CHANNELS * FRAMES_PER_ID * max(1, ids.shape[-1])
            base = phrase_seed(feeds, self._seed)
            for k, name in enumerate(self._noise):
                feeds[name] = np.random.default_rng([base, k]).standard_normal(size, dtype=np.float32)
        return self._session.run(output_names, feeds, run_options)

    def __getattr__(self, name: str) -> Any:
        return getattr(self._session, name)
