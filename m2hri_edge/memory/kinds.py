"""What kind of preference a question asks about and a memory holds, measured with the embedder.

MiniLM's cosine between "Any ideas for what I could do this weekend?" and "In my free time I love
surfing." is 0.05, no nearer than the user's favourite animals (0.05) or food (0.06): the question
names no activity and the statement no weekend. Both are near the same *kind* of preference, though.
Each text is compared with one short description per kind; a softmax of those similarities says
which kinds it is about, and the kind affinity of two texts (0 when either is about no kind in
particular, 1 when both are surely about the same) is high when a question and a memory are about
the same kind, whatever their words.

The kinds are the everyday preferences and personal facts of a companion conversation; a text about none
of them has a flat distribution and an affinity near 0 with everything, so it neither gains nor loses.
"""

from __future__ import annotations

import threading
from collections.abc import Sequence

import numpy as np

from m2hri_edge.backends.base import Embedder

# kind -> its description (what is embedded); plain words, none from the study's scripts
PREFERENCE_KINDS: dict[str, str] = {
    "colour": "colours: a favourite colour",
    "food": "food: a favourite dish or meal to eat",
    "drink": "drinks: a favourite drink",
    "activity": "hobbies and pastimes: activities to do for fun in free time",
    "music": "music: a favourite kind of music to listen to",
    "animal": "animals: a favourite animal",
    "sport": "sports: a favourite sport to watch or play",
    "book": "books: a favourite book to read",
    "film": "films: a favourite movie or TV show",
    "place": "places: a favourite place or travel destination",
    # facts about the person rather than tastes: what a companion is told and asked about again
    "family": "family: brothers, sisters, parents, children and relatives",
    "pet": "pets: a pet animal that lives at home and its name",
    "work": "work: a job, profession or occupation",
    "home": "home: where one grew up, comes from or lives",
    "health": "health: allergies, illnesses and things to avoid",
    "language": "languages: a language one speaks or is learning",
    "vehicle": "vehicles: a car, bike or motorbike one drives or rides",
    "instrument": "instruments: a musical instrument one plays or practises",
    "season": "seasons: a favourite season or time of year",
    "team": "teams: a sports team or club one supports",
}

# softmax temperature over the cosine similarities to the descriptions: MiniLM puts a statement
# about one kind about 0.2 nearer to its description than to the runner-up (0.55 vs 0.35)
KIND_TEMPERATURE = 0.05

_KIND_VECTORS: dict[tuple[str, int], np.ndarray] = {}
_LOCK = threading.Lock()


def _unit(vecs: np.ndarray) -> np.ndarray:
    vecs = np.asarray(vecs, dtype=np.float32)
    return vecs / np.maximum(np.linalg.norm(vecs, axis=-1, keepdims=True), 1e-12)


def kind_vectors(embedder: Embedder) -> np.ndarray:
    """The kinds' description embeddings (unit rows, in :data:`PREFERENCE_KINDS` order), once per model."""
    key = (embedder.model_id, int(embedder.dim))
    with _LOCK:
        vecs = _KIND_VECTORS.get(key)
    if vecs is None:
        vecs = _unit(embedder.embed(list(PREFERENCE_KINDS.values())))
        vecs.setflags(write=False)
        with _LOCK:
            _KIND_VECTORS[key] = vecs
    return vecs


def profiles(vecs: np.ndarray, kinds: np.ndarray, temperature: float = KIND_TEMPERATURE) -> np.ndarray:
    """Each embedding's distribution over the kinds: a softmax of its similarities to them (one row each)."""
    sims = _unit(np.atleast_2d(vecs)) @ kinds.T / temperature
    sims = np.exp(sims - sims.max(axis=1, keepdims=True))
    return sims / sims.sum(axis=1, keepdims=True)


def kind_affinity(query: np.ndarray, texts: np.ndarray, kinds: np.ndarray) -> np.ndarray:
    """The kind affinity of each row of ``texts`` (embeddings) to the ``query`` embedding.

    The chance that the two name the same kind, rescaled so that a text about no kind in particular
    (a flat distribution) scores 0 and two texts sure of the same kind score 1; at least -1/(kinds - 1).
    """
    if len(texts) == 0:
        return np.zeros(0, dtype=np.float32)
    n = len(kinds)
    same = profiles(texts, kinds) @ profiles(query, kinds)[0]
    return (same - 1.0 / n) / (1.0 - 1.0 / n)


def affinity_of(embedder: Embedder, query: str | np.ndarray, texts: Sequence[str] | np.ndarray) -> np.ndarray:
    """:func:`kind_affinity` from texts (or embeddings), with ``embedder``'s kind descriptions."""
    qvec = embedder.embed([query])[0] if isinstance(query, str) else query
    tvecs = embedder.embed(list(texts)) if not isinstance(texts, np.ndarray) else texts
    return kind_affinity(np.asarray(qvec), np.asarray(tvecs), kind_vectors(embedder))
