# Wheels for users without a compiler, and the sdist, built and tested on a hosting CI
# (the project's own CI, .ci/run, builds and tests the Linux x86_64 wheel and the sdist
# on every change). What is built is configured in pyproject.toml, [tool.cibuildwheel].
name: wheels

on:
  push:
    tags: ["v*"]
  pull_request:
  workflow_dispatch:

jobs:
  wheels:
    name: wheels on ${{ matrix.os }}
    runs-on: ${{ matrix.os }}
    strategy:
      fail-fast: false
      matrix:
        # one native runner per platform and architecture: no emulation
        os: [ubuntu-24.04, ubuntu-24.04-arm, macos-13, macos-14, windows-2022]
    steps:
      - uses: actions/checkout@v4
      - name: clang-cl on PATH (the kernels use GCC's vector extensions, which MSVC lacks)
        if: runner.os == 'Windows'
        shell: bash
        run: echo "C:\Program Files\LLVM\bin" >> "$GITHUB_PATH"
      - uses: pypa/cibuildwheel@v3.2
        env:
          CIBW_ARCHS: native
      - uses: actions/upload-artifact@v4
        with:
          name: wheels-${{ matrix.os }}
          path: wheelhouse/*.whl

  sdist:
    runs-on: ubuntu-24.04
    steps:
      - uses: actions/checkout@v4
      - uses: actions/setup-python@v5
        with:
          python-version: "3.12"
      - name: build the sdist, and a wheel from it
        run: |
          python -m pip install build
          python -m build
      - name: the wheel built from the sdist flies, from another folder
        run: |
          python -m venv /tmp/venv
          /tmp/venv/bin/pip install dist/*.tar.gz
          cd /tmp && /tmp/venv/bin/vsqp-link hil --out smoke.mcap
          /tmp/venv/bin/vsqp-link logs check smoke.mcap
      - uses: actions/upload-artifact@v4
        with:
          name: sdist
          path: dist/*.tar.gz
