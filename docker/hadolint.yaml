# hadolint settings for docker/Dockerfile; tests/test_deployment.py lints with them. Every rule hadolint has counts,
# down to style; each ignored rule has its reason on the line above it.
failure-threshold: style
ignored:
  # DL3008 (pin the versions of apt packages): the one apt package named here, python3-venv, comes from the base
  # image's Ubuntu 24.04 archive like everything rosdep installs; Ubuntu drops superseded versions from its archive,
  # so a pinned version would break the build at the next security update instead of making it reproducible.
  - DL3008
