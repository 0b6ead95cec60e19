"""placemate: the application: the command line, trials, demo, evaluator, benchmarks."""
