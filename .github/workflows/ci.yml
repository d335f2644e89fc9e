# CI: install as the README says, run the tests, regenerate the CI-sized reference report,
# publish it (artifact + job summary) and gate it against the committed reports/reference.
# .ci/run runs the same steps on a plain machine; .ci/workflow-local runs this file's `run:`
# steps in order on this machine (see README "Continuous integration").
name: ci

on:
  push:
    branches: [main]
  pull_request:
  workflow_dispatch:

permissions:
  contents: read

concurrency:
  group: ci-${{ github.ref }}
  cancel-in-progress: true

jobs:
  test-and-benchmark:
    runs-on: ubuntu-latest
    timeout-minutes: 60
    env:
      PYTHONUNBUFFERED: "1"
      REPORT_DIR: reports/ci
    steps:
      - name: Check out
        uses: actions/checkout@v4

      - name: Set up Python 3.11
        uses: actions/setup-python@v5
        with:
          python-version: "3.11"
          cache: pip

      - name: Install (README "Run the tests")
        run: |
          python -m pip install --upgrade pip
          pip install -e ".[test]" -e plugins/markerbench-opencv -e "plugins/markerbench-hsmt4ft[train]" -e plugins/markerbench-chess-corners -e plugins/markerbench-apriltag

      - name: Chromium for the report's browser test
        run: command -v chromium >/dev/null 2>&1 || sudo apt-get install -y -qq chromium || true

      - name: Tests
        run: python -m pytest

      - name: Flat memory (1,000,000 vs 10,000 patches, bootstrap and error analysis on)
        run: python benchmarks/memory_flat.py --small 10000 --big 1000000 --max-ratio 1.25

      - name: Wheels outside the checkout
        # builds every wheel, installs them in a fresh venv outside the checkout, runs the CLI there
        run: .ci/wheels

      - name: Benchmark on the standard CI-sized sets
        # exit 1 = a detector failed on some dataset; its row is judged by the gate below
        run: |
          rc=0
          markerbench reference --out "$REPORT_DIR" --quiet || rc=$?
          if [ "$rc" -gt 1 ]; then exit "$rc"; fi

      - name: Report to the job summary
        run: cat "$REPORT_DIR/report.md" >> "$GITHUB_STEP_SUMMARY"

      - name: Regression gate against reports/reference
        run: |
          rc=0
          markerbench compare reports/reference "$REPORT_DIR" --retime --require-same-rows --markdown "$REPORT_DIR/compare.md" \
            --json "$REPORT_DIR/compare.json" || rc=$?
          if [ -f "$REPORT_DIR/compare.md" ]; then cat "$REPORT_DIR/compare.md" >> "$GITHUB_STEP_SUMMARY"; fi
          exit "$rc"

      - name: Upload the report folder
        if: always()
        uses: actions/upload-artifact@v4
        with:
          name: markerbench-report
          path: reports/ci
          if-no-files-found: warn
          retention-days: 30
