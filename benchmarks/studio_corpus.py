"""Coverage of the prompt corpus and of the default session plan (thesis sec. 3.1).

For the whole corpus and for the default plan (150 sentences chosen greedily, as
``talkinghead studio plan`` does): SAPI phones covered of 43 (and of the 40 that the CMU dictionary
produces through the phone mapping), viseme pairs covered of those occurring in English (at least
once per million words: CMU pronunciations weighted by the bundled language model's unigrams, word
joins included), the number of takes and the recording time. For comparison, the coverage of the
same number of sentences taken in corpus order instead of greedily, and the sentences the greedy
choice needs to reach full pair coverage; and how the pair count and coverage change with the
"occurs in English" threshold.

Prints one JSON object.

    .venv/bin/python benchmarks/studio_corpus.py [-n 150]
"""

from __future__ import annotations

import argparse
import json
import time

from talkinghead.speech.phones import SAPI_PHONES
from talkinghead.studio.corpus import SENTENCES
from talkinghead.studio.coverage import english, measure
from talkinghead.studio.plan import DEFAULT_SENTENCES, choose_sentences, make_plan, plan_minutes


def figures(sentences: list[str]) -> dict:
    d = measure(sentences).to_dict()
    return {
        "sentences": d["sentences"],
        "phones_covered": d["phones_covered"],
        "phones_of": len(SAPI_PHONES),
        "phones_in_english": d["phones_in_english"],
        "viseme_pairs_covered": d["viseme_pairs_covered"],
        "viseme_pairs_in_english": d["viseme_pairs_in_english"],
        "viseme_pair_coverage": d["viseme_pair_coverage"],
        "missing_viseme_pairs": d["missing_viseme_pairs"],
    }


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("-n", type=int, default=DEFAULT_SENTENCES, help="sentences of the plan")
    args = ap.parse_args()
    t0 = time.perf_counter()
    eng = english()
    t_inventory = time.perf_counter() - t0
    order = choose_sentences(len(SENTENCES))
    chosen = [SENTENCES[i] for i in order[: args.n]]
    t_greedy = time.perf_counter() - t0 - t_inventory
    full = len(eng.pairs)
    needed = next(
        k
        for k in range(1, len(order) + 1)
        if figures([SENTENCES[i] for i in order[:k]])["viseme_pairs_covered"] == full
    )
    takes = make_plan(args.n)
    out = {
        "corpus": figures(list(SENTENCES)),
        "plan": {
            **figures(chosen),
            "takes": len(takes),
            "speech_takes": sum(t.kind == "speech" for t in takes),
            "conversation_takes": sum(t.kind == "conversation" for t in takes),
            "recording_minutes": round(plan_minutes(takes), 1),
        },
        "corpus_order_same_n": figures(list(SENTENCES[: args.n])),
        "greedy_sentences_for_full_pair_coverage": needed,
        "english_min_rate_per_word": eng.min_rate,
        "other_thresholds": [
            {
                "min_rate_per_word": rate,
                "viseme_pairs_in_english": len(english(rate).pairs),
                "corpus_covers": len(english(rate).pairs & set(measure(list(SENTENCES)).pair_counts)),
                "plan_covers": len(english(rate).pairs & set(measure(chosen).pair_counts)),
            }
            for rate in (1e-5, 1e-7, 1e-8)
        ],
        "english_viseme_pairs_possible": 22 * 22 - 1,
        "seconds_inventory": round(t_inventory, 2),
        "seconds_greedy_all": round(t_greedy, 2),
    }
    print(json.dumps(out))


if __name__ == "__main__":
    main()
