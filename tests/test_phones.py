import pytest

from talkinghead.errors import InputError
from talkinghead.speech import phones


def test_table_2_1_has_43_phones_in_22_visemes():
    assert len(phones.SAPI_PHONES) == 43
    assert sorted(phones.VISEME_PHONES) == list(range(1, 23))
    assert phones.viseme("sil") == 1
    assert phones.viseme("m") == phones.viseme("b") == phones.viseme("p") == 22
    assert phones.viseme("uw") == phones.viseme("w") == 8


def test_every_arpabet_phone_maps_to_sapi_and_back():
    for arpa, sapi in phones.ARPABET_TO_SAPI.items():
        assert sapi in phones.PHONE_VISEME
        assert phones.sapi_to_arpabet(sapi) == arpa
    assert phones.arpabet_to_sapi("AH0") == "ah"
    assert phones.arpabet_to_sapi("hh") == "h"


def test_unknown_phones_raise_input_error():
    with pytest.raises(InputError, match="unknown phone"):
        phones.viseme("xx")
    with pytest.raises(InputError, match="ARPAbet"):
        phones.arpabet_to_sapi("QQ")


def test_ipa_diphthongs_affricates_and_marks():
    assert phones.ipa_to_arpabet("tʃˈeɪndʒ") == ["CH", "EY", "N", "JH"]
    assert phones.ipa_to_arpabet("bˈaɪ nˈaʊ") == ["B", "AY", "N", "AW"]
    assert phones.ipa_to_arpabet("spˈiːkɚ") == ["S", "P", "IY", "K", "ER"]
    toks = phones.ipa_tokens("pˈuːl")
    # the stress mark goes with the vowel after it, the length mark with the vowel before it
    assert toks == [("P", [0]), ("UW", [1, 2, 3]), ("L", [4])]


def test_ipa_unknown_symbol_is_an_error():
    with pytest.raises(InputError, match="no English phone"):
        phones.ipa_to_arpabet("ʘa")
