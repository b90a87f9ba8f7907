#!/usr/bin/env bash
# The test command: installs what the tests need, then runs every test.
#   1. Python packages of the independent checks (scikit-learn, numpy, laspy + lazrs, mcap + mcap-ros2-support,
#      copclib), python3-gdal and chromium (Debian).
#   2. cargo test over the whole workspace (unit tests, tests/tests.rs end-to-end, and the
#      readers' mutation test, crates/kerrain-io/tests/mutation.rs, which prints its line
#      "mutation: N cases (...): E clean errors, K Ok, 0 panics, ...").
#      Then the API docs, with every broken or private intra-doc link an error.
#   3. The independent checks on the release binary: scikit-learn (check_sklearn.py) and
#      LAS/LAZ files written by laspy (check_las.py), PointCloud2 MCAP files written by
#      mcap-ros2-support (check_mcap.py), COPC files written by copclib (check_copc.py),
#      GDAL reading the rasters of `kerrain run pipelines/ci.toml` (check_geotiff.py; needs
#      gdal-bin, installed here when missing) and GDAL's COG validator on them and on a
#      1584 x 784 map (check_cog.py; runs with Debian's python3 for its python3-gdal, installed
#      here when missing), report.html self-contained with its pictures embedded, rendered
#      headless by Debian's chromium (check_report.py; chromium installed here when missing).
#   4. The staged pipeline on a real one-node Slurm started by scripts/slurm/test.sh
#      (installs slurmctld, slurmd, slurm-client and munge when missing): plan -> learn ->
#      a 4-task array of `kerrain tiles` -> stitch, byte-identical to `kerrain run`, also
#      after two array tasks are cancelled and the array is resubmitted.
set -euo pipefail
cd "$(dirname "$0")/.."
if ! command -v gdalinfo >/dev/null; then
  (apt-get update -qq && apt-get install -y -qq gdal-bin) >/dev/null || sudo apt-get install -y -qq gdal-bin
fi
if ! /usr/bin/python3 -c "import osgeo_utils.samples.validate_cloud_optimized_geotiff" 2>/dev/null; then
  (apt-get update -qq && apt-get install -y -qq python3-gdal) >/dev/null || sudo apt-get install -y -qq python3-gdal
fi
if ! command -v chromium >/dev/null; then
  (apt-get update -qq && apt-get install -y -qq chromium) >/dev/null || sudo apt-get install -y -qq chromium
fi
python3 -m pip install --quiet --disable-pip-version-check -r tests/python/requirements.txt
mkdir -p target
cargo test --workspace 2>&1 | tee target/test.log
RUSTDOCFLAGS="-D warnings" cargo doc --workspace --no-deps --quiet
grep '^mutation: ' target/test.log
cargo build --release --quiet
python3 tests/python/check_sklearn.py target/release/kerrain
python3 tests/python/check_las.py target/release/kerrain
python3 tests/python/check_mcap.py target/release/kerrain
python3 tests/python/check_copc.py target/release/kerrain
python3 tests/python/check_geotiff.py target/release/kerrain pipelines/ci.toml
/usr/bin/python3 tests/python/check_cog.py target/release/kerrain pipelines/ci.toml
/usr/bin/python3 tests/python/check_report.py target/release/kerrain pipelines/ci.toml
scripts/slurm/test.sh target/release/kerrain
echo "all tests passed"
