"""Measurement, apart from the product: every stage's evaluation on external data and every benchmark.

One module per area, importing the stages it measures (never the other way round): ``coordination`` and
``addressee`` (the coordinator and the addressee model on addressee / hospital data), ``memory`` and
``locomo`` (recall and answers on LoCoMo), ``memory_bench`` (the store against ChromaDB), ``personality``
(the study's judges against human ratings), ``perception``, ``identity`` and ``wer`` (speech, camera cues,
user identity), ``bridge`` (round trips to nao_client), ``bench`` and ``roofline`` (the whole loop, the
decode roofline). The commands over it are thin: ``cli`` (``m2hri eval``), ``bench`` (``m2hri bench``);
``m2hri memory bench`` and ``m2hri bridge bench`` call in from their stage's CLI.
"""
