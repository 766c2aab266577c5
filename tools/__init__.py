"""Developer tools: python -m tools.gen_docs writes the reference tables of docs/."""
