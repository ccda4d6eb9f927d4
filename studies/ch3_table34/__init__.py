"""Chapter 3 search-and-track study: Table 3.4 with threats (seed Sections 3.6-3.7)."""
