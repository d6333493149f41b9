//! Naming the terrain from how the robot answers its commands (seed chapter 6): the robot
//! is the sensor. This module holds the online estimator of the seed's reduced motion model
//! (Eq. 6.4, 15 weights over a moving window); the classifier (PCA and an RBF SVM) builds
//! on its weights.
//!
//! Pure and synchronous.

pub mod data;
pub mod model;
pub mod online;
pub mod pca;
pub mod score;
pub mod svm;
pub mod train;
pub mod window;

pub use model::TerrainModel;
pub use online::{Classified, Classifier, WindowState};
pub use pca::{Pca, PcaError};
pub use train::TrainParams;
pub use window::{Regression, WindowEstimate, WindowParams, WindowedLs};
