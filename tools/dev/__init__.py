"""Programs for developers: regenerate bundled data, check that a change keeps the plans."""
