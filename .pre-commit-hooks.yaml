# pre-commit hook: validate cannula design files and apply the design rules.
# Adopt it in another repository's .pre-commit-config.yaml (see the README):
#   - repo: <this repository's URL>
#     rev: <a tag or commit>
#     hooks:
#       - id: cannula-check
-   id: cannula-check
    name: cannula check (concentric-tube robot design files)
    description: "Validates design files and applies the design rules; prints one line per problem (file, line, rule, message)."
    entry: cannula check
    language: python
    files: (^|/)designs/.*\.toml$
    types: [toml]
