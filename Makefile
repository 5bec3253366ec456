# Shortcuts for the scripts in packaging/ (the README's two commands call them directly).
.PHONY: run test benchmark package
run:
	bash packaging/run.sh
test:
	bash packaging/test.sh
benchmark:
	bash packaging/setup.sh && .venv/bin/python benchmarks/run.py
package:
	bash packaging/package.sh
