# malformed on purpose: not YAML
name: [unclosed
