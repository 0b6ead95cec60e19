"""The speech process: utterances in, parsed expressions out."""
