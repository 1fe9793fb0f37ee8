"""Dataset statistics: counts, vocabulary, sentence lengths, annotator agreement and outliers."""
