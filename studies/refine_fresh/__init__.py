"""The NLP refiner on targets never used in planning: guide-set size, guide form, polish, mpso-nlp."""
