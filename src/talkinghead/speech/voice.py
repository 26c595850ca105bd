"""Loading the piper voice quickly: its alignment-patched, optimised ONNX graph cached on disk.

``PiperVoice.load(..., include_alignments=True)`` reads the 63 MB model, patches it in memory so
the graph also outputs each phoneme's sample count (the timing :mod:`talkinghead.speech.piper_chunks`
reads), and hands the bytes to onnxruntime, which optimises the graph. That is about a second of
every ``say``, more than the speech itself takes to synthesise. The patched graph, optimised at
onnxruntime's *extended* level (the level whose result does not depend on the processor), is
written once to the cache (``voices/`` under :func:`talkinghead.cache.cache_root`) and later
sessions load it directly. The file name digests the model file, onnxruntime's and piper's
versions and the machine type, so a new model or library makes a new file.

A voice is always run from the cached graph (the first call writes it, then loads it like every
later call), so the speech is the same on the first and the later calls. Without a writable cache
the voice is patched in memory each time, as piper does it.

The graph's noise is drawn from a seed of each phrase (:mod:`talkinghead.speech.voice_noise`), so a
phrase sounds the same whatever was spoken before it, in any process.
"""

from __future__ import annotations

import contextlib
import hashlib
import json
import logging
import os
import platform
from importlib.metadata import version
from pathlib import Path
from typing import Any

from talkinghead.cache import cache_root
from talkinghead.speech.voice_noise import SeededSession, seed_noise

log = logging.getLogger(__name__)

FOLDER = "voices"
"""Sub-folder of the cache holding the optimised voice graphs."""
SEED = 0
"""Mixed into every phrase's noise seed (:func:`~talkinghead.speech.voice_noise.phrase_seed`). The VITS
graph draws noise for the phoneme durations and the waveform; seeded by the phrase, a text is spoken
the same way every time (the same ``say`` command gives the same video, and a server the same voice
for the same request)."""
GRAPH_PATCH = "alignments+phrase-noise"
"""What :func:`_patched` changes in the graph; part of the cached file's name, so a graph patched
otherwise is made again."""


def _options(optimised: Path | None = None) -> Any:
    """onnxruntime session options: no busy-waiting worker threads (on two cores they would take
    the processor from rendering, which runs beside the speech), and with ``optimised`` the file
    the extended-level optimised graph is written to."""
    # heavy: loads the ONNX runtime only when a voice is used
    import onnxruntime

    opts = onnxruntime.SessionOptions()
    opts.add_session_config_entry("session.intra_op.allow_spinning", "0")
    opts.add_session_config_entry("session.inter_op.allow_spinning", "0")
    if optimised is not None:
        opts.graph_optimization_level = onnxruntime.GraphOptimizationLevel.ORT_ENABLE_EXTENDED
        opts.optimized_model_filepath = str(optimised)
    return opts


def cached_graph(model: Path, cache: Path) -> Path:
    """Where the optimised, alignment-patched graph of ``model`` is kept under ``cache``."""
    # heavy: loads the ONNX runtime only when a voice is used
    import onnxruntime

    st = model.stat()
    payload = [
        str(model.resolve()),
        st.st_size,
        st.st_mtime_ns,
        onnxruntime.__version__,
        version("piper-tts"),
        platform.machine(),
        GRAPH_PATCH,
    ]
    key = hashlib.sha256(json.dumps(payload).encode()).hexdigest()[:16]
    return cache / FOLDER / f"{model.stem}-{key}.onnx"


def _patched(model: Path) -> bytes:
    """``model`` with the alignment output added (piper's own patch) and its noise made inputs
    (:func:`~talkinghead.speech.voice_noise.seed_noise`), serialised."""
    # heavy: the ONNX protobuf library, needed only to patch a voice graph
    import onnx

    # heavy: imports piper and onnx
    from piper.patch_voice_with_alignment import add_alignment_output

    graph = onnx.load(str(model))
    try:
        add_alignment_output(graph)
    except ValueError as e:  # already patched: piper uses it as it is
        log.debug("voice %s not patched: %s", model, e)
    seed_noise(graph)
    return graph.SerializeToString()


def _write_graph(model: Path, target: Path) -> None:
    """Optimise the patched ``model`` and write it to ``target`` atomically (a temporary name in the
    same folder, then renamed: concurrent writers each finish their own file)."""
    # heavy: loads the ONNX runtime only when a voice is used
    import onnxruntime

    target.parent.mkdir(parents=True, exist_ok=True)
    tmp = target.with_name(f".{target.name}.{os.getpid()}.tmp")
    try:
        onnxruntime.InferenceSession(
            _patched(model), sess_options=_options(tmp), providers=["CPUExecutionProvider"]
        )
        os.replace(tmp, target)
    finally:
        with contextlib.suppress(FileNotFoundError):
            tmp.unlink()


def load_voice(model: str | os.PathLike, config: str | os.PathLike, cache: Path | None = None) -> Any:
    """A :class:`piper.PiperVoice` of ``model`` and ``config`` whose session also returns phoneme
    alignments and draws each phrase's noise from that phrase's seed, loaded from the cached optimised
    graph (written first when missing). ``cache`` defaults to :func:`talkinghead.cache.cache_root`."""
    # heavy: loads the ONNX runtime only when a voice is used
    import onnxruntime

    # heavy: piper imports onnxruntime and its espeak-ng phonemiser
    from piper import PiperVoice

    # heavy: part of piper, imported with it
    from piper.config import PiperConfig

    model = Path(model)
    with open(config, encoding="utf-8") as fh:
        settings = PiperConfig.from_dict(json.load(fh))
    source: str | bytes
    try:
        target = cached_graph(model, cache_root(cache))
        if not target.is_file():
            _write_graph(model, target)
        source = str(target)
    except OSError as e:
        log.warning("cannot cache the optimised voice (%s); patching it in memory", e)
        source = _patched(model)
    session = onnxruntime.InferenceSession(
        source, sess_options=_options(), providers=["CPUExecutionProvider"]
    )
    return PiperVoice(config=settings, session=SeededSession(session, SEED))
