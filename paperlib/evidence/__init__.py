"""The evidence: interval statistics, the paper's claims as data, the rules they replaced, summaries, the report."""
