"""Background worker (claim loop and jobs); the web service issue fills it in."""
