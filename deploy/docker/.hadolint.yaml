# hadolint settings for deploy/docker/Dockerfile (checked by tests/compose/test_compose_files.py).
ignored:
  # Pinned apt versions vanish from the mirror with every Debian point release and security update, which
  # would break every build; the packages come from the base image's Debian 12 suite instead, and an image
  # is reproduced by its tag (docs/deploy.md: upgrading and rolling back), not by a rebuild.
  - DL3008
