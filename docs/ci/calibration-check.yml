# Example GitHub Actions workflow: check the camera calibration of every new calibration log.
#
# Copy to .github/workflows/calibration-check.yml of the repository that holds the flight logs, with
# ci/calibration.toml and ci/thresholds.toml (this folder) next to it. Each log is one job of
# `uamtool batch`; the job recomputes T_body_cam by hand-eye against motion capture (what
# `uamtool calib check` does) and compares it with the stored calibration. The step fails (exit 3)
# when any log is out of tolerance or cannot be evaluated; junit.xml shows one test case per log.
name: calibration-check

on:
  push:
    paths: ["logs/calib/**", "calibration/**", "ci/**"]
  pull_request:
    paths: ["logs/calib/**", "calibration/**", "ci/**"]
  schedule:
    - cron: "0 3 * * 1"        # and every Monday, against the latest stored calibration
  workflow_dispatch:

jobs:
  calibration:
    runs-on: ubuntu-latest
    timeout-minutes: 30
    steps:
      - uses: actions/checkout@v4
        with:
          lfs: true              # logs are usually in Git LFS

      - uses: actions/setup-python@v5
        with:
          python-version: "3.11"

      - name: Install uamtool
        run: python -m pip install "uamtool @ git+https://example.org/lab/uamtool.git@v0.1.0"

      - name: Calibration checks (one job per log, both cores)
        run: >
          uamtool -q batch ci/calibration.toml
          --out runs/calibration
          --workers 2
          --check ci/thresholds.toml
          --junit runs/calibration/junit.xml

      - name: Batch report (figures of the deviations per log)
        if: always()
        run: uamtool -q report runs/calibration

      - name: Keep the results
        if: always()
        uses: actions/upload-artifact@v4
        with:
          name: calibration-check
          path: |
            runs/calibration/summary.*
            runs/calibration/junit.xml
            runs/calibration/report.html
            runs/calibration/jobs/*/manifest.json

      - name: Show the test cases
        if: always()
        uses: mikepenz/action-junit-report@v4
        with:
          report_paths: runs/calibration/junit.xml
