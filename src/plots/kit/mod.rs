//! The drawing kit every figure (the studies' too) is made with. It knows nothing of runs or
//! scenarios: files and fonts ([`render`]), colours and strokes ([`style`]), axis numbers
//! ([`scale`]), the title-and-legend frame ([`legend`]), charts of lines ([`panel`]) and
//! families of lines ([`series`]).

pub(crate) mod legend;
pub(crate) mod panel;
pub(crate) mod render;
pub(crate) mod scale;
pub(crate) mod series;
pub(crate) mod style;
