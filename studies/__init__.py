"""Research studies: questions about quality (coverage on validation or held-out maps), one script
each, run from the repository root as ``python -m studies.NAME``; their committed results are in
``studies/results/`` (the speed benchmarks are ``bench/``)."""
