from talkinghead.speech.text import normalize_words


def test_words_are_lower_case_without_punctuation():
    assert normalize_words("Hello, World! Don't panic.") == ["hello", "world", "don't", "panic"]


def test_numbers_become_words():
    assert normalize_words("2 boxes") == ["two", "boxes"]
    assert normalize_words("in 1999") == ["in", "nineteen", "ninety", "nine"]
    assert normalize_words("the 21st") == ["the", "twenty", "first"]
    assert normalize_words("3.5") == ["three", "point", "five"]
    assert normalize_words("1,000") == ["one", "thousand"]
    assert normalize_words("$3.50") == ["three", "dollars", "and", "fifty", "cents"]
    assert normalize_words("the 1990s") == ["the", "nineteen", "nineties"]


def test_symbols_and_hyphens():
    assert normalize_words("salt & pepper") == ["salt", "and", "pepper"]
    assert normalize_words("x-ray 50%") == ["x", "ray", "fifty", "percent"]


def test_abbreviations_are_said_in_full():
    assert normalize_words("Dr. Smith met Mr. Jones") == ["doctor", "smith", "met", "mister", "jones"]
    assert normalize_words("I said no. Room No. 5") == ["i", "said", "no", "room", "number", "five"]
