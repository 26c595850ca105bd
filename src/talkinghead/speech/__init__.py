"""Speech front end: phone set, text normalisation, TTS, forced alignment."""
