"""Speech features: audio decoding, acoustic frames, transcripts and word vectors (no FastAPI, no torch)."""
