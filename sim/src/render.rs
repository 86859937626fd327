//! Pictures of a simulation with MuJoCo's own renderer (`mjv_updateScene`, `mjr_render`),
//! headless: mujoco-rs opens an offscreen OpenGL context through EGL (Mesa's llvmpipe
//! software renderer works; no GPU or display is needed). libEGL is loaded at run time, so a
//! machine without it builds and runs everything else, and [`FrameRenderer::new`] says why it
//! cannot render.

use crate::physics::Physics;
use crate::{Result, SimError};
use mujoco_rs::prelude::{MjData, MjModel, MjvCamera};
use mujoco_rs::renderer::MjRenderer;
use std::sync::Arc;

/// Where the free camera looks from.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct View {
    /// Point looked at, m.
    pub lookat: [f64; 3],
    /// Distance from it, m.
    pub distance: f64,
    /// Azimuth and elevation, deg.
    pub azimuth: f64,
    pub elevation: f64,
}

impl Default for View {
    /// The robot (base at the origin) and the paper's target at [−2, −1, 1], seen from the side.
    fn default() -> Self {
        Self {
            lookat: [-1.1, -0.5, 1.0],
            distance: 6.5,
            azimuth: 210.0,
            elevation: -20.0,
        }
    }
}

/// One rendered picture: `height` rows of `width` RGB pixels, top row first.
#[derive(Debug, Clone, PartialEq)]
pub struct Frame {
    pub width: u32,
    pub height: u32,
    pub rgb: Vec<u8>,
}

/// An offscreen renderer that draws the present state of a [`Physics`].
#[derive(Debug)]
pub struct FrameRenderer {
    renderer: MjRenderer,
    /// A copy of the state being drawn (MuJoCo's scene update needs mutable data).
    data: Option<MjData<Arc<MjModel>>>,
    width: u32,
    height: u32,
}

fn render_error(what: &str, error: &dyn std::error::Error) -> SimError {
    let mut text = format!("{what}: {error}");
    let mut source = error.source();
    while let Some(cause) = source {
        text += &format!(": {cause}");
        source = cause.source();
    }
    SimError::Render(text)
}

impl FrameRenderer {
    /// Opens an offscreen context of `width` × `height` pixels (at most the model's 1280 × 960
    /// offscreen buffer) for the scenes of `physics`.
    pub fn new(physics: &Physics, width: u32, height: u32, view: View) -> Result<Self> {
        if width == 0 || height == 0 || width > 1280 || height > 960 {
            return Err(SimError::Config(format!(
                "frame size {width}x{height} must be within 1x1 and 1280x960"
            )));
        }
        let mut camera = MjvCamera::new_free(physics.model());
        camera.lookat = view.lookat;
        camera.distance = view.distance;
        camera.azimuth = view.azimuth;
        camera.elevation = view.elevation;
        let renderer = MjRenderer::builder()
            .width(width)
            .height(height)
            .rgb(true)
            .depth(false)
            .camera(camera)
            .build(physics.model())
            .map_err(|e| render_error("cannot open an offscreen OpenGL context", &e))?;
        Ok(Self {
            renderer,
            data: None,
            width,
            height,
        })
    }

    /// Draws the present state of `physics`.
    pub fn frame(&mut self, physics: &Physics) -> Result<Frame> {
        let model = physics.shared_model();
        if self
            .data
            .as_ref()
            .is_some_and(|data| !std::ptr::eq(data.model(), &*model))
        {
            self.data = None;
        }
        let data = self.data.get_or_insert_with(|| MjData::new(model));
        data.qpos_mut().copy_from_slice(physics.data().qpos());
        data.qvel_mut().copy_from_slice(physics.data().qvel());
        data.forward();
        self.renderer
            .sync_data(data)
            .map_err(|e| render_error("cannot update the scene", &e))?;
        self.renderer
            .render()
            .map_err(|e| render_error("cannot render", &e))?;
        let rgb = self
            .renderer
            .rgb_flat()
            .ok_or_else(|| SimError::Render("the renderer returned no RGB image".into()))?
            .to_vec();
        Ok(Frame {
            width: self.width,
            height: self.height,
            rgb,
        })
    }
}
