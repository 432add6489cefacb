# Broken on purpose (tests/test_deployment.py): not YAML
executor:
  ros__parameters: [unclosed
