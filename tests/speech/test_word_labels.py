"""Labels that are no words, whatever the format: invisible ones (zero-width or direction marks, a byte-order
mark, a lone accent) are skipped with a note as silence is, and control characters never reach a reply."""

from __future__ import annotations

import json

import pytest

from app.speech.timed_words import RawWord, is_invisible, spoken_words, without_controls
from app.speech.transcripts import parse_transcript


@pytest.mark.parametrize("label", ["\u200b", "\ufeff", "\u0301", "\u202e", "\u200d\u200c", "\x00", "\x1b"])
def test_invisible_labels_are_skipped_with_a_note(label: str) -> None:
    words = [{"word": "hello", "start": 0.1, "end": 0.4}, {"word": label, "start": 0.5, "end": 1.0}]
    transcript = parse_transcript(json.dumps(words), duration=2.0)
    assert [w.word for w in transcript.words] == ["hello"]
    assert transcript.skipped == ("1 labels without a visible character (zero-width or direction marks, a lone accent) "
                                  "were skipped",)


@pytest.mark.parametrize("word", ["é", "e\u0301", "👍", "?", "3", "خانه\u200cها", "👩\u200d💻", "ﷺ"])
def test_words_with_a_visible_character_are_words(word: str) -> None:
    assert not is_invisible(word)
    transcript = parse_transcript(json.dumps([{"word": word, "start": 0.1, "end": 0.4}]), duration=1.0)
    assert [w.word for w in transcript.words] == [word]  # joiners inside a word (Persian, emoji) are kept


def test_control_characters_are_removed_from_words() -> None:
    words = [{"word": "he\u0000llo", "start": 0.3, "end": 0.7}, {"word": "wor\u001b[31mld", "start": 0.8, "end": 1.2}]
    transcript = parse_transcript(json.dumps(words), duration=2.0)
    assert [w.word for w in transcript.words] == ["hello", "wor[31mld"]
    assert transcript.skipped == ()
    assert without_controls("a\tb") == "a\tb" and without_controls("a\x7fb\x85") == "ab\x85"  # NEL is whitespace


def test_textgrid_and_table_labels_are_cleaned_as_json_ones() -> None:
    tsv = "0.1\t0.4\thel\x07lo\n0.5\t0.9\t\u200b\n"
    transcript = parse_transcript(tsv, duration=1.0)
    assert [w.word for w in transcript.words] == ["hello"] and len(transcript.skipped) == 1


def test_spoken_words_counts_each_kind_it_skips() -> None:
    raw = [RawWord("sil", 0, 0.1, "a"), RawWord("so", 0.1, 0.2, "b"), RawWord("\u200b", 0.2, 0.3, "c"),
           RawWord("<unk>", 0.3, 0.4, "d")]
    words, notes = spoken_words(raw)
    assert words == [raw[1]]
    assert notes == ["2 silence or noise labels ('<unk>', 'sil') were skipped",
                     "1 labels without a visible character (zero-width or direction marks, a lone accent) were skipped"]
