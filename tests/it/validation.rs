//! The validation layer is really listening: a deliberate misuse is caught.

use ash::vk;

#[test]
fn validation_layer_reports_misuse() {
    let device = crate::common::device();
    assert!(device.validation_errors().is_empty());
    // A buffer of size 0 violates VUID-VkBufferCreateInfo-size-00912.
    let info = vk::BufferCreateInfo::default()
        .size(0)
        .usage(vk::BufferUsageFlags::STORAGE_BUFFER);
    // SAFETY: the invalid size is the point of the test; the layer reports it
    // before the driver sees it, and whatever comes back is destroyed at once.
    unsafe {
        if let Ok(buffer) = device.raw().create_buffer(&info, None) {
            device.raw().destroy_buffer(buffer, None);
        }
    }
    let errors = device.validation_errors();
    assert!(
        errors.iter().any(|e| e.contains("00912")),
        "the validation layer did not report a zero-sized buffer: {errors:?}"
    );
}
