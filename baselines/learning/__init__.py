"""Learners shared by the chapters (BCFW structured SVM, boosting, MLP unaries), against a model protocol."""
