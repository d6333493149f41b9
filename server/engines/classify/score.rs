//! Scoring labelled predictions: accuracy, the confusion matrix, and which terrains a model
//! mistakes for each other (its alike groups).

use serde::Serialize;

/// Accuracy and confusion of labelled predictions.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct Score {
    pub samples: usize,
    pub accuracy: f64,
    /// Labels of the rows and columns; the last column counts samples labelled
    /// unfamiliar or not yet labelled.
    pub labels: Vec<String>,
    /// `confusion[truth][predicted]`.
    pub confusion: Vec<Vec<usize>>,
}

impl Score {
    /// Groups of labels mistaken for each other in at least `share` of their samples (the
    /// mean of both ways), each sorted, joined transitively.
    pub fn alike(&self, share: f64) -> Vec<Vec<String>> {
        let k = self.labels.len();
        let mut group: Vec<usize> = (0..k).collect();
        for i in 0..k {
            for j in i + 1..k {
                if self.pair_share(i, j) >= share {
                    let (from, to) = (group[j], group[i]);
                    group
                        .iter_mut()
                        .filter(|g| **g == from)
                        .for_each(|g| *g = to);
                }
            }
        }
        let mut out: Vec<Vec<String>> = (0..k)
            .map(|g| {
                (0..k)
                    .filter(|&i| group[i] == g)
                    .map(|i| self.labels[i].clone())
                    .collect::<Vec<_>>()
            })
            .filter(|g| g.len() > 1)
            .collect();
        out.sort();
        out
    }

    /// How often the members of `group` are mistaken for each other: the mean over its
    /// pairs of [`Self::pair_share`].
    pub fn mistaken_share(&self, group: &[String]) -> f64 {
        let idx: Vec<usize> = group
            .iter()
            .filter_map(|g| self.labels.iter().position(|l| l == g))
            .collect();
        let pairs: Vec<f64> = idx
            .iter()
            .enumerate()
            .flat_map(|(a, &i)| idx[a + 1..].iter().map(move |&j| (i, j)))
            .map(|(i, j)| self.pair_share(i, j))
            .collect();
        pairs.iter().sum::<f64>() / pairs.len().max(1) as f64
    }

    /// The mean of the share of `i`'s samples named `j` and of `j`'s named `i`.
    fn pair_share(&self, i: usize, j: usize) -> f64 {
        let of = |a: usize, b: usize| {
            let n: usize = self.confusion[a].iter().sum();
            self.confusion[a][b] as f64 / n.max(1) as f64
        };
        0.5 * (of(i, j) + of(j, i))
    }

    /// The share of samples named right or as a terrain alike to the truth (one of
    /// `alike`'s groups holds both).
    pub fn accuracy_alike(&self, alike: &[Vec<String>]) -> f64 {
        let k = self.labels.len();
        let same = |t: usize, p: usize| {
            t == p
                || alike
                    .iter()
                    .any(|g| g.contains(&self.labels[t]) && g.contains(&self.labels[p]))
        };
        let right: usize = (0..k)
            .flat_map(|t| (0..k).map(move |p| (t, p)))
            .filter(|&(t, p)| same(t, p))
            .map(|(t, p)| self.confusion[t][p])
            .sum();
        right as f64 / self.samples.max(1) as f64
    }

    /// Scores `(truth, predicted)` pairs; a prediction outside `labels` (unfamiliar, none)
    /// lands in the last column.
    pub fn of<'a>(
        labels: &[String],
        pairs: impl IntoIterator<Item = (&'a str, Option<&'a str>)>,
    ) -> Score {
        let k = labels.len();
        let mut confusion = vec![vec![0usize; k + 1]; k];
        let (mut n, mut right) = (0usize, 0usize);
        for (truth, pred) in pairs {
            let Some(t) = labels.iter().position(|l| l == truth) else {
                continue;
            };
            let p = pred
                .and_then(|p| labels.iter().position(|l| l == p))
                .unwrap_or(k);
            confusion[t][p] += 1;
            n += 1;
            right += usize::from(t == p);
        }
        Score {
            samples: n,
            accuracy: if n > 0 { right as f64 / n as f64 } else { 0.0 },
            labels: labels.to_vec(),
            confusion,
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn labels(l: &[&str]) -> Vec<String> {
        l.iter().map(|s| s.to_string()).collect()
    }

    /// Terrains mistaken for each other in a fifth of their samples (both ways on average)
    /// are alike, transitively; a one-way slip of 15 % is not.
    #[test]
    fn alike_terrains_are_those_mistaken_for_each_other() {
        let l = labels(&["a", "b", "c", "d"]);
        let mut pairs: Vec<(&str, Option<&str>)> = Vec::new();
        let mut add = |t: &'static str, p: &'static str, n: usize| {
            pairs.extend(std::iter::repeat_n((t, Some(p)), n));
        };
        add("a", "a", 60);
        add("a", "b", 40);
        add("b", "b", 100);
        add("b", "c", 0);
        add("c", "c", 75);
        add("c", "b", 25);
        add("d", "d", 85);
        add("d", "a", 15);
        let score = Score::of(&l, pairs);
        // a-b: (40 % + 0 %) / 2 = 20 %; b-c: (0 + 25 %) / 2 = 12.5 %; a-d: 7.5 %.
        assert_eq!(score.alike(0.2), vec![labels(&["a", "b"])]);
        assert_eq!(score.alike(0.12), vec![labels(&["a", "b", "c"])]);
        assert!(score.alike(0.3).is_empty());
        assert!((score.mistaken_share(&labels(&["a", "b"])) - 0.2).abs() < 1e-12);
        assert!((score.accuracy - 320.0 / 400.0).abs() < 1e-12);
        let alike = score.alike(0.2);
        assert!((score.accuracy_alike(&alike) - 360.0 / 400.0).abs() < 1e-12);
    }
}
